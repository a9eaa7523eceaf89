"""Weights come in through one check, from a file, a result's arrays or a policy's: every float
array finite, the weights within [w_min, w_max], the stored network spec JSON of bounded depth."""

from __future__ import annotations

import numpy as np
import pytest
from tiny import dreach, tiny_spec, write_spec

import dreach as dr
from dreach.exceptions import WeightsError
from dreach.files.io import write_npz_atomic


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("w")
    spec = dr.load_spec(tiny_spec(seeds=[5]))
    dr.train(spec, tmp / "t")
    return spec, tmp / "t" / "weights.npz", {k: np.asarray(v) for k, v in np.load(tmp / "t" / "weights.npz").items()}


def bad_weights(state: dict) -> list[tuple[str, dict, str]]:
    w = state["w"]
    return [("nan", {**state, "w": np.where(np.arange(w.size).reshape(w.shape) == 0, np.nan, w)},
             r"array w holds NaN or inf; allowed: finite values"),
            ("1e6", {**state, "w": np.full_like(w, 1e6)},
             r"array w must be float weights in \[w_min, w_max\] = \[10.0, 1000.0\]"),
            ("1e9", {**state, "w": np.full_like(w, 1e9)}, r"array w must be float weights in \[w_min")]


def test_the_library_refuses_what_the_cli_refuses(trained, tmp_path):
    spec, _, state = trained
    for label, bad, pattern in bad_weights(state):
        path = tmp_path / f"{label}.npz"
        write_npz_atomic(path, bad)
        with pytest.raises(WeightsError, match=rf"^{path}: {pattern}"):
            dr.SNNPolicy.from_weights(path)
        with pytest.raises(WeightsError, match=rf"^weights: {pattern}"):
            dr.SNNPolicy.from_weights(bad)
        with pytest.raises(WeightsError, match=rf"^weights: {pattern}"):
            dr.evaluate(spec, bad)
        with pytest.raises(WeightsError, match=rf"^{path}: {pattern}"):
            dr.evaluate(spec, path)


def test_a_spec_entry_of_200000_nested_brackets_is_one_line(trained, tmp_path, capsys):
    spec, _, state = trained
    path = tmp_path / "deep.npz"
    write_npz_atomic(path, {**state, "spec": np.array("[" * 200_000 + "]" * 200_000)})
    with pytest.raises(WeightsError, match=rf"^{path}: spec: JSON nested deeper than 32 levels"):
        dr.load_weights(path)
    with pytest.raises(WeightsError, match=rf"^{path}: spec: JSON nested deeper than 32 levels"):
        dr.SNNPolicy.from_weights(path)
    with pytest.raises(WeightsError, match=rf"^{path}: its network spec differs"):
        dr.evaluate(spec, path)
    spec_path = write_spec(tmp_path / "s.yaml", tiny_spec(seeds=[5]))
    res = dreach("evaluate", str(spec_path), "--weights", str(path), "--out", str(tmp_path / "ev"),
                 "--no-progress")
    assert res.returncode == 2 and res.stderr.count("\n") == 1 and "Traceback" not in res.stderr, res.stderr
    assert "its network spec differs" in res.stderr

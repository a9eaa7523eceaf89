"""Checkpoint format versions: 3 is written (no all-zero ``hl``), 2 still loads bit-exactly, any
other version is refused in one line (WeightsError; exit 2 through the CLI)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from committed import assert_same_within_ulps

from dreach.exceptions import WeightsError
from dreach.loop.build import save_weights
from dreach.snn.checkpoint import CHECKPOINT_VERSION, spec_fingerprint
from dreach.snn.network import JointNetworks
from dreach.spec import NetworkSpec

# Written by the engine at commit a91c5d9 (checkpoint version 2) by
#   e = JointNetworks(NET, 2, 2, [3, 4]); _drive(e, 4); np.savez_compressed(path, **e.state_dict())
V2_FILE = Path(__file__).parent / "data" / "checkpoint_v2.npz"
NET = NetworkSpec.model_validate({"preset": "dreach",
                                  "populations": {"sensory": 6, "action": 6, "reward": 3}})


def _drive(eng: JointNetworks, cycles: range) -> list:
    """The generator's inputs: cycle c draws from default_rng(c); run 1 freezes from cycle 2."""
    out = []
    for c in cycles:
        rs = np.random.default_rng(c)
        out.append(eng.step(rs.uniform(-90, 90, (2, 2)), rs.uniform(-90, 90, (2, 2)),
                            rs.random((2, 2)), rs.random((2, 2)), np.array([True, c < 2])))
    return out


def _v2() -> dict:
    with np.load(V2_FILE) as z:
        d = {k: z[k] for k in z.files}
    # the spec fingerprint is today's (fields added to NetworkSpec since then change it; the
    # format is what is tested here)
    d["spec"] = np.array(spec_fingerprint(NET))
    return d


def test_version_3_is_written_without_hl(tmp_path):
    eng = JointNetworks(NET, 2, 2, [3, 4])
    assert CHECKPOINT_VERSION == 3
    assert not hasattr(eng.state, "hl")
    save_weights(eng, tmp_path / "ck.npz")
    with np.load(tmp_path / "ck.npz") as z:
        assert int(z["version"]) == 3 and "hl" not in z.files


def _as_v2(state: dict) -> dict:
    """Today's state dict in the version-2 layout: an all-zero ``hl`` beside ``w``."""
    d = dict(state)
    d["version"] = np.array(2)
    d["hl"] = np.zeros_like(d["w"])
    return d


def test_version_2_file_holds_what_todays_engine_computes():
    """The committed v2 file (written on another CPU) against today's engine after the same 4
    cycles: integer and boolean state exactly, floats within tests/committed.py's ULPS (another
    CPU's exp may round differently in the last bit; bit-identity is a same-machine promise)."""
    d = _v2()
    assert int(d["version"]) == 2 and d["hl"].shape == d["w"].shape and not d["hl"].any()
    ref = JointNetworks(NET, 2, 2, [3, 4])
    _drive(ref, range(4))
    ref_state = ref.state_dict()
    for key in ref_state:
        if key not in ("version", "spec"):
            assert_same_within_ulps(d[key], ref_state[key], err_msg=key)


def test_version_2_file_loads_and_continues():
    """The committed v2 file restored, then 3 more cycles: the same spikes as 7 uninterrupted
    cycles of today's engine, and every float within 1e-9 relative (the file's last-bit
    differences on another CPU may grow through 3 cycles of exp and products, never to this)."""
    d = _v2()
    ref = JointNetworks(NET, 2, 2, [3, 4])
    _drive(ref, range(4))
    back = JointNetworks(NET, 2, 2, [0, 0])
    back.load_state_dict(d)
    for a, b in zip(_drive(ref, range(4, 7)), _drive(back, range(4, 7)), strict=True):
        for x, y in zip(a, b, strict=True):
            if np.issubdtype(np.asarray(x).dtype, np.floating):
                np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-12)
            else:
                np.testing.assert_array_equal(y, x)
    assert ref.weights().std() > 0.0 and not np.array_equal(ref.weights(), _weights_at_start())


def test_version_2_layout_loads_and_continues_bit_exactly(tmp_path):
    """A v2 file written on this machine (today's state in the v2 layout) restored, then 3 more
    cycles == 7 uninterrupted cycles: every output and every state array bit for bit."""
    ref = JointNetworks(NET, 2, 2, [3, 4])
    _drive(ref, range(4))
    path = tmp_path / "v2.npz"
    np.savez_compressed(path, **_as_v2(ref.state_dict()))
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    back = JointNetworks(NET, 2, 2, [0, 0])
    back.load_state_dict(d)
    for a, b in zip(_drive(ref, range(4, 7)), _drive(back, range(4, 7)), strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    sa, sb = ref.state_dict(), back.state_dict()
    assert sa.keys() == sb.keys()
    for key in sa:
        np.testing.assert_array_equal(sa[key], sb[key], err_msg=key)


def _weights_at_start() -> np.ndarray:
    return JointNetworks(NET, 2, 2, [3, 4]).weights()


@pytest.mark.parametrize("version,match", [(1, "format version 1 is not one this engine reads"),
                                           (4, "format version 4 is not one"),
                                           ("three", "is not an integer"),
                                           (None, "no format version")])
def test_other_versions_are_one_line_weights_errors(tmp_path, version, match):
    d = _v2()
    if version is None:
        del d["version"]
    else:
        d["version"] = np.array(version)
    path = tmp_path / "ck.npz"
    np.savez(path, **d)
    eng = JointNetworks(NET, 2, 2, [3, 4])
    before = eng.state_dict()
    with pytest.raises(WeightsError, match=match) as exc:
        JointNetworks.load(path, NET)
    assert "\n" not in str(exc.value)
    with pytest.raises(WeightsError, match=match):
        eng.load_state_dict(d)
    after = eng.state_dict()
    for key in before:  # refused before anything was written
        np.testing.assert_array_equal(before[key], after[key], err_msg=key)


def test_unknown_version_through_the_cli_is_exit_2(tmp_path, cli):
    """`dreach evaluate --weights` of a checkpoint of version 99: one line on stderr, exit 2."""
    from tiny import tiny_spec, write_spec

    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5], schedule=[{"reward": "towards",
                                                                      "steps": 3}]))
    code, _, err = cli("train", str(spec), "--out", str(tmp_path / "t"), "--no-progress")
    assert code == 0, err
    z = dict(np.load(tmp_path / "t/weights.npz"))
    assert int(z["version"]) == 3
    z["version"] = np.array(99)
    np.savez(tmp_path / "v99.npz", **z)
    code, _, err = cli("evaluate", str(spec), "--out", str(tmp_path / "e"), "--no-progress",
                       "--weights", str(tmp_path / "v99.npz"))
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, (code, err)
    assert "v99.npz" in lines[0] and "format version 99" in lines[0], lines[0]

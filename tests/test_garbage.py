"""Property test: random bytes, random YAML and mutated valid files fed to every loader give a
one-line DreachError or a valid result, never another exception; mutated datasets and checkpoints
are never accepted with other contents."""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from tiny import ROOT, tiny_spec

from dreach.arms.ik.datafile import load_dataset
from dreach.exceptions import DatasetError, DreachError, WeightsError
from dreach.loop import build
from dreach.runs import experiment
from dreach.runs import journal as journal_mod
from dreach.spec import ExperimentSpec, load_spec

SETTINGS = settings(max_examples=int(__import__("os").environ.get("DREACH_FUZZ_EXAMPLES", 100)), deadline=None,
                    derandomize="DREACH_FUZZ_EXAMPLES" not in __import__("os").environ,
                    suppress_health_check=[HealthCheck.function_scoped_fixture])
VALID_SPEC = (ROOT / "experiments/quickstart.yaml").read_bytes()
DATASET = (ROOT / "data/ur5_test.csv").read_bytes()

yaml_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=12)


def _mutate(data: bytes, edits) -> bytes:
    buf = bytearray(data)
    for pos, value, kind in edits:
        if not buf:
            break
        i = pos % len(buf)
        if kind == 0:
            buf[i] = value
        elif kind == 1:
            del buf[i]
        else:
            buf.insert(i, value)
    return bytes(buf)


edits = st.lists(st.tuples(st.integers(0, 10**9), st.integers(0, 255), st.integers(0, 2)),
                 min_size=1, max_size=6)


def _one_line(exc: DreachError) -> None:
    assert "\n" not in str(exc) and str(exc)


def _load_spec_bytes(tmp_path, data: bytes):
    path = tmp_path / "garbage.yaml"
    path.write_bytes(data)
    try:
        return load_spec(path)
    except DreachError as exc:
        _one_line(exc)
        return None


@SETTINGS
@given(data=st.binary(max_size=300))
def test_random_bytes_as_a_spec(tmp_path, data):
    _load_spec_bytes(tmp_path, data)


@SETTINGS
@given(value=yaml_values)
def test_random_yaml_as_a_spec(tmp_path, value):
    _load_spec_bytes(tmp_path, yaml.safe_dump(value).encode())


def _leaves(x, path=()):
    """(key path, scalar) of every leaf of parsed YAML (dict keys and list indices)."""
    if isinstance(x, dict):
        for k, v in x.items():
            yield from _leaves(v, (*path, k))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _leaves(v, (*path, i))
    else:
        yield path, x


def _says_what_the_file_says(spec: ExperimentSpec, data, base) -> None:
    """Every leaf the YAML sets is in the accepted spec with that value (a relative input path
    resolved from the file's directory; a value the spec converts must convert to it): no key is
    ignored, no value replaced by a default or another file's."""
    dumped = spec.model_dump(mode="json")
    for path, leaf in _leaves(data):
        node = dumped
        for key in path:
            if not (isinstance(node, dict) and key in node
                    or isinstance(node, list) and isinstance(key, int) and key < len(node)):
                pytest.fail(f"{path}: accepted but not in the spec")
            node = node[key]
        if path[-1] == "path" and isinstance(leaf, str) and leaf:
            assert Path(node) == (base / leaf).resolve(), path
        elif leaf is None or node is None or isinstance(node, dict | list):
            assert node == leaf, (path, node, leaf)
        else:
            assert type(node)(leaf) == node, (path, node, leaf)


VALID_DATA = yaml.safe_load(VALID_SPEC)


@SETTINGS
@given(changes=edits)
def test_mutated_valid_spec(tmp_path, changes):
    """A mutated quickstart spec is refused in one line or accepted with what it says; one that
    parses to the original's data (a change in a comment or spacing) is the original spec."""
    data = _mutate(VALID_SPEC, changes)
    spec = _load_spec_bytes(tmp_path, data)
    if spec is None:
        return
    parsed = yaml.safe_load(data.decode("utf-8"))
    _says_what_the_file_says(spec, parsed, tmp_path)
    if parsed == VALID_DATA:
        assert spec == _load_spec_bytes(tmp_path, VALID_SPEC)


def test_the_valid_spec_says_what_it_says(tmp_path):
    """The check above holds for the unmutated file and fails for a spec that drops a key."""
    spec = _load_spec_bytes(tmp_path, VALID_SPEC)
    _says_what_the_file_says(spec, VALID_DATA, tmp_path)
    other = spec.model_copy(update={"name": "other"})
    with pytest.raises(AssertionError):
        _says_what_the_file_says(other, VALID_DATA, tmp_path)


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("ds")
    shutil.copy(ROOT / "data/ur5_test.json", d / "ds.json")
    return d


@SETTINGS
@given(changes=edits)
def test_mutated_dataset_is_refused(dataset_dir, changes):
    data = _mutate(DATASET, changes)
    (dataset_dir / "ds.csv").write_bytes(data)
    if data == DATASET:
        return
    with pytest.raises(DatasetError) as info:
        load_dataset(dataset_dir / "ds.csv", 6)
    _one_line(info.value)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    d = tmp_path_factory.mktemp("ck")
    spec = ExperimentSpec.model_validate(tiny_spec([5], schedule=[{"reward": "towards", "steps": 3}]))
    experiment.train(spec, d / "t", show_progress=False)
    nets = build.make_networks(spec, [5])
    return d, spec, (d / "t/weights.npz").read_bytes(), nets


@SETTINGS
@given(changes=edits)
def test_mutated_checkpoint_is_refused_or_unchanged(checkpoint, changes):
    d, spec, raw, nets = checkpoint
    path = d / "m.npz"
    path.write_bytes(_mutate(raw, changes))
    try:
        build.load_weights(nets, path)
    except WeightsError as exc:
        _one_line(exc)
        return
    with np.load(d / "t/weights.npz") as z:  # accepted: then the arrays must be the original ones
        for key, value in nets.state_dict().items():
            if key in z.files:
                assert np.array_equal(value, z[key]), key


@SETTINGS
@given(data=st.one_of(st.binary(max_size=200), yaml_values.map(lambda v: __import__("json").dumps(v).encode()),
                      st.lists(st.text(max_size=12), max_size=5).map(
                          lambda f: __import__("json").dumps({"command": "run", "files": f}).encode())))
def test_garbage_manifest(tmp_path, data):
    """A damaged manifest is an OutputError; --overwrite never removes a file outside the dir."""
    from dreach.exceptions import OutputError
    from dreach.files.outdir import OutputDir

    out = tmp_path / "o"
    out.mkdir(exist_ok=True)
    (tmp_path / "outside.txt").write_text("keep")
    (out / "manifest.json").write_bytes(data)
    for opts in ({}, {"resume": True}, {"overwrite": True}):
        try:
            OutputDir.claim(out, "run", "sha", **opts)
        except OutputError as exc:
            _one_line(exc)
        (out / "manifest.json").write_bytes(data)
    assert (tmp_path / "outside.txt").read_text() == "keep"


@pytest.fixture(scope="module")
def resume_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("rs")
    spec = ExperimentSpec.model_validate(tiny_spec([5], output={"checkpoint_s": 0}))
    from dreach.files.outdir import OutputDir

    out = OutputDir.claim(d / "o", "run", "sha")
    journal = journal_mod.Journal(out, [5], True)
    nets = build.make_networks(spec, [5])
    journal_mod.checkpoint(out, journal, nets, "sha", 0, None)
    return out, journal, nets, (d / "o" / journal_mod.CHECKPOINT).read_bytes()


@SETTINGS
@given(changes=edits)
def test_mutated_resume_checkpoint(resume_dir, changes):
    out, journal, nets, raw = resume_dir
    (out.root / journal_mod.CHECKPOINT).write_bytes(_mutate(raw, changes))
    out.resumed = True
    try:
        stage, _ = journal_mod.restore(out, journal, nets, "sha")
    except DreachError as exc:
        _one_line(exc)
        return
    # accepted: then what it restored is the original checkpoint's contents
    with np.load(io.BytesIO(raw)) as z:
        orig = {k: z[k] for k in z.files}
    assert stage == json.loads(str(orig["meta"]))["stage"]
    restored = nets.state_dict()
    assert any(f"net/{key}" in orig for key in restored)
    for key, value in restored.items():
        if f"net/{key}" in orig:
            assert np.array_equal(value, orig[f"net/{key}"]), key

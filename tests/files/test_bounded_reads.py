"""Every file dreach reads is a regular file read with a stated limit, every number fits, and no
input is written: each case one line on stderr, exit 2, nothing changed."""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from pathlib import Path

import pytest
from tiny import ROOT, cli_lines, refused, tiny_spec, write_spec

from dreach.exceptions import DatasetError, OutputError, SpecError
from dreach.files.io import json_depth, parse_json
from dreach.spec import load_spec

UR5 = ROOT / "data" / "ur5_train.csv"


def dataset_copy(tmp_path, name="d", edit=None, prefix=b""):
    """A copy of the UR5 training set (rows changed by ``edit``), with a sidecar that matches."""
    lines = UR5.read_text().splitlines(keepends=True)
    if edit is not None:
        lines = edit(lines)
    csv = tmp_path / f"{name}.csv"
    csv.write_bytes(prefix + "".join(lines).encode())
    meta = json.loads((ROOT / "data" / "ur5_train.json").read_text())
    meta["sha256"] = hashlib.sha256(csv.read_bytes()).hexdigest()
    csv.with_suffix(".json").write_text(json.dumps(meta))
    return csv


def fifo(path):
    os.mkfifo(path)
    return path


# ----------------------------------------------------------------------------- specs
@pytest.mark.parametrize("make", [lambda p: "/dev/zero", lambda p: fifo(p / "s.yaml"),
                                  lambda p: p])
def test_a_spec_that_is_not_a_regular_file_is_one_line(tmp_path, capsys, make):
    line = refused(capsys, "validate", str(make(tmp_path)), match="expected a spec file")
    assert "FIFO" in line or "device" in line or "directory" in line


def test_a_yaml_alias_bomb_is_refused_before_it_expands(tmp_path, capsys):
    rows = ['a: &a ["x","x","x","x","x","x","x","x","x"]']
    for prev, name in zip("abcdefgh", "bcdefghi", strict=True):
        rows.append(f"{name}: &{name} [{','.join([f'*{prev}'] * 9)}]")
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("\n".join(rows) + "\n")
    assert len(bomb.read_bytes()) < 1100
    refused(capsys, "validate", str(bomb), match="alias")


def test_a_huge_value_is_quoted_as_a_short_excerpt(tmp_path):
    spec = tmp_path / "s.yaml"
    spec.write_text("name: tiny\nrobot: {kind: ur5, dof: '" + "7" * 200_000 + "'}\n")
    with pytest.raises(SpecError) as exc:
        load_spec(spec)
    assert len(str(exc.value)) < 300 and "robot.dof" in str(exc.value)


@pytest.mark.parametrize("where,value", [("robot.dof", True), ("runs.seeds", [True]),
                                         ("metrics.timeout_steps", False)])
def test_a_boolean_is_not_a_number(tmp_path, where, value):
    section, key = where.split(".")
    spec = write_spec(tmp_path / "s.yaml", tiny_spec(**{section: {key: value}}))
    with pytest.raises(SpecError, match="boolean"):
        load_spec(spec)


def test_a_seed_beyond_int64_is_refused(tmp_path):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec(runs={"seeds": [2**64]}))
    with pytest.raises(SpecError, match="runs.seeds"):
        load_spec(spec)


# ----------------------------------------------------------------------------- JSON
def test_json_depth_limit_and_no_recursion_error():
    deep = b"[" * 100_000 + b"]" * 100_000
    with pytest.raises(OutputError, match="nested deeper"):
        parse_json(deep, "x.json")
    assert json_depth('{"a": ["[[[", {"b": 1}]}') == 3  # brackets inside strings do not count
    with pytest.raises(OutputError, match="damaged JSON"):
        parse_json(b'{"a": NaN}', "x.json")


def test_a_deeply_nested_manifest_is_one_line(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    out = tmp_path / "o"
    out.mkdir()
    (out / "manifest.json").write_text("[" * 50_000 + "]" * 50_000)
    refused(capsys, "train", str(spec), "--out", str(out), "--no-progress", "--overwrite",
            match="nested deeper")


# ----------------------------------------------------------------------------- datasets
def _spec_with_train(tmp_path, csv):
    return write_spec(tmp_path / "s.yaml", tiny_spec([5], dataset={"train": {
        "n": 100, "seed": 1, "path": str(csv)}}))


def test_a_fifo_dataset_is_named_as_a_fifo(tmp_path, capsys):
    spec = _spec_with_train(tmp_path, fifo(tmp_path / "d.csv"))
    refused(capsys, "train", str(spec), "--out", str(tmp_path / "o"), "--no-progress",
            match="is a FIFO")
    assert not (tmp_path / "o").exists()


def test_a_dataset_with_a_byte_order_mark_loads(tmp_path):
    from dreach.arms.ik.datafile import load_dataset

    frame = load_dataset(dataset_copy(tmp_path, prefix=b"\xef\xbb\xbf"), 6, "ur5")
    assert len(frame) == 100 and frame["id"].iloc[0] == 0


def _row_edit(col: str, value: str):
    def edit(lines):
        header = lines[0].strip().split(",")
        cells = lines[1].rstrip("\n").split(",")
        for c in col.split("+"):
            cells[header.index(c)] = value
        return [lines[0], ",".join(cells) + "\n", *lines[2:]]
    return edit


def test_a_zero_quaternion_is_one_line_in_check_dataset(tmp_path, capsys):
    csv = dataset_copy(tmp_path, edit=_row_edit("quat_x+quat_y+quat_z+quat_w", "0"))
    refused(capsys, "check-dataset", str(csv), match="norm 0")


def test_an_id_beyond_the_exact_integers_is_one_line(tmp_path):
    from dreach.arms.ik.datafile import load_dataset

    csv = dataset_copy(tmp_path, edit=_row_edit("id", str(2**63 + 10)))
    with pytest.raises(DatasetError, match="line 2 is beyond"):
        load_dataset(csv, 6, "ur5")


def test_an_overflowing_position_is_one_line(tmp_path):
    from dreach.arms.ik.datafile import load_dataset

    csv = dataset_copy(tmp_path, edit=_row_edit("x_m", "1e300"))
    with pytest.raises(DatasetError, match="x_m on line 2"):
        load_dataset(csv, 6, "ur5")


def test_a_deeply_nested_sidecar_is_one_line(tmp_path, capsys):
    csv = dataset_copy(tmp_path)
    csv.with_suffix(".json").write_text("{\"a\":" * 30_000 + "1" + "}" * 30_000)
    refused(capsys, "check-dataset", str(csv), match="nested deeper")


def test_a_fifo_as_weights_is_one_line(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    refused(capsys, "evaluate", str(spec), "--weights", str(fifo(tmp_path / "w.npz")), "--out",
            str(tmp_path / "o"), "--no-progress", match="is a FIFO")


# ----------------------------------------------------------------------------- inputs never written
def test_gen_dataset_refuses_a_json_out(tmp_path, capsys):
    refused(capsys, "gen-dataset", "--robot", "chain", "--dof", "2", "--n", "3", "--out",
            str(tmp_path / "x.json"), match="one file")
    assert not list(tmp_path.iterdir())


def test_gen_dataset_spec_force_never_writes_over_the_spec(tmp_path, capsys):
    spec = tmp_path / "s.csv"  # a spec that a dataset path names
    data = tiny_spec(robot={"kind": "chain", "dof": 2},
                     dataset={"train": {"n": 3, "seed": 1, "path": str(tmp_path / "tr.csv")},
                              "test": {"n": 3, "seed": 2, "path": str(spec)}})
    write_spec(spec, data)
    before = spec.read_bytes()
    refused(capsys, "gen-dataset", "--spec", str(spec), "--force", match="is an input")
    assert spec.read_bytes() == before and not (tmp_path / "tr.csv").exists()


def test_an_output_dir_never_writes_over_a_datasets_sidecar(tmp_path, capsys):
    folder = tmp_path / "data"
    folder.mkdir()
    csv = dataset_copy(folder, name="manifest")  # its sidecar is manifest.json
    shutil.copy(ROOT / "data" / "ur5_test.csv", folder / "t.csv")
    shutil.copy(ROOT / "data" / "ur5_test.json", folder / "t.json")
    side = csv.with_suffix(".json").read_bytes()
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5], dataset={
        "train": {"n": 100, "seed": 1, "path": str(csv)},
        "test": {"n": 100, "seed": 2, "path": str(folder / "t.csv")}}))
    code, _, err = cli_lines(capsys, "train", str(spec), "--out", str(folder), "--no-progress")
    assert code == 2 and len(err) == 1 and "manifest.json" in err[0], err
    link = tmp_path / "via_link"
    link.symlink_to(folder)
    code, _, err = cli_lines(capsys, "train", str(spec), "--out", str(link), "--no-progress",
                             "--overwrite")
    assert code == 2 and len(err) == 1, err
    assert csv.with_suffix(".json").read_bytes() == side


# ----------------------------------------------------------------------------- robots, sweeps, benches
def test_a_fifo_as_urdf_is_one_line(tmp_path):
    from dreach.exceptions import RobotError
    from dreach.urdf.read import load_urdf_robot

    with pytest.raises(RobotError, match="is a FIFO"):
        load_urdf_robot(fifo(tmp_path / "arm.urdf"), "tool")


def test_copies_of_an_edited_urdf_do_not_pile_up(tmp_path):
    import importlib

    robots = importlib.import_module("dreach.urdf.describe")
    chain = robots.chain_robot(2)
    text = Path(chain.urdf_path).read_text()
    mine = tmp_path / "arm.urdf"
    made = []
    for edit in range(3):  # three edits of the same file
        mine.write_text(text.replace('name="chain2"', f'name="chain2e{edit}"', 1))
        made.append(Path(robots.load_urdf_robot(mine, chain.tool_link).urdf_path))
        os.utime(made[-1], (1, 1))  # as if last used long ago
    assert len(set(made)) == 3
    assert [p for p in made if p.exists()] == [made[-1]]


def test_a_damaged_bench_json_for_replot_is_one_line(tmp_path, capsys):
    bench = tmp_path / "bench.json"
    bench.write_text('{"rows": ' + "[" * 10_000 + "]" * 10_000 + ', "summary": {}}')
    refused(capsys, "bench-realtime", "--replot", str(bench), "--out", str(tmp_path / "o"),
            match="nested deeper")


@pytest.mark.parametrize("args", [("gen-dataset", "--robot", "chain", "--dof", "2", "--seed",
                                   str(2**64), "--out", "x.csv"),
                                  ("bench-ik", "--seed", str(2**63)),
                                  ("bench-realtime", "--seed", str(2**63), "--dof", "1",
                                   "--backend", "numba", "--threads", "1")])
def test_a_seed_beyond_int64_on_the_command_line_is_one_line(tmp_path, capsys, monkeypatch, args):
    monkeypatch.chdir(tmp_path)
    refused(capsys, *args, match="--seed: allowed 0-9223372036854775807")
    assert not list(tmp_path.iterdir())


def test_run_sweep_refuses_realtime(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5], sweep={"dof": [1], "train_targets": [1]}))
    refused(capsys, "run", str(spec), "--realtime", "--out", str(tmp_path / "o"), "--no-progress",
            match="--realtime: not for a sweep")
    assert not (tmp_path / "o").exists()


def test_a_deeply_nested_sweep_task_file_counts_as_missing(tmp_path):
    from dreach.files.outdir import OutputDir
    from dreach.sweep.store import TaskStore, unit_name

    owned = OutputDir.claim(tmp_path / "o", "run (sweep)", "sha")
    store = TaskStore(owned, {"spec_sha256": "sha"})
    task = tmp_path / "o" / f"{unit_name('snn', 1, 1, 5)}.json"
    task.parent.mkdir(parents=True)
    task.write_text("[" * 200_000 + "]" * 200_000)
    assert store.load("snn", 1, 1, 5, need_state=False) is None
    store.save("snn", 1, 1, 5, {"targets": ""}, {"worker": "w", "wall_s": 0.0}, None)
    assert store.load("snn", 1, 1, 5, need_state=False)["rows"] == {"targets": ""}
    owned.release()


def test_bench_png_gets_the_mode_of_open_and_an_encoder_error_keeps_the_old_one(tmp_path,
                                                                                  monkeypatch):
    import matplotlib.figure

    from dreach.bench.report import plot_rtf

    rows = [{"backend": "numba", "threads": 1, "loop": "snn", "preset": "paper", "dof": d,
             "status": "ok", "rtf": 10.0 / d} for d in (1, 2, 4)]
    png = tmp_path / "bench.png"
    old = os.umask(0o022)
    try:
        plot_rtf(rows, png)
    finally:
        os.umask(old)
    assert png.stat().st_mode & 0o777 == 0o644
    before = png.read_bytes()

    def broken(self, *a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", broken)
    with pytest.raises(OutputError, match="No space left"):
        plot_rtf(rows, png)
    assert png.read_bytes() == before and sorted(p.name for p in tmp_path.iterdir()) == ["bench.png"]


def test_weights_reached_through_a_hard_link_are_never_overwritten(tmp_path, capsys):
    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5]))
    train = tmp_path / "t"
    assert cli_lines(capsys, "train", str(spec), "--out", str(train), "--no-progress")[0] == 0
    link = tmp_path / "elsewhere.npz"
    os.link(train / "weights.npz", link)  # the same file under another name
    before = link.read_bytes()
    line = refused(capsys, "evaluate", str(spec), "--weights", str(link), "--out", str(train),
                   "--no-progress", "--overwrite", match="is an input")
    assert "weights.npz" in line and link.read_bytes() == before
    assert (train / "weights.npz").read_bytes() == before


def test_a_small_input_costs_its_size_not_the_limit(tmp_path):
    """read_input asks for the size the file has: reading a 100-byte dataset under its 2 GiB
    limit once allocated the whole limit (read(limit + 1))."""
    import tracemalloc

    from dreach.files.io import read_input

    path = tmp_path / "small.csv"
    path.write_bytes(b"x" * 100)
    tracemalloc.start()
    try:
        assert read_input(path, "dataset CSV", 2 << 30) == b"x" * 100
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 4 << 20, peak  # the file, and one 1 MiB read that finds its end


def _zeros_npz(path, n_bytes: int) -> None:
    """An .npz of one float64 array of zeros, deflated: n_bytes inflate from ~n_bytes / 1000."""
    import zipfile

    import numpy as np

    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf, \
            zf.open("w.npy", "w", force_zip64=True) as fh:
        np.lib.format.write_array_header_1_0(fh, {"descr": "<f8", "fortran_order": False,
                                                  "shape": (n_bytes // 8,)})
        block = bytes(1 << 20)
        for _ in range(n_bytes // len(block)):
            fh.write(block)


def test_an_npz_that_inflates_past_its_bound_is_refused_before_inflating(tmp_path, monkeypatch):
    import tracemalloc

    from dreach.exceptions import WeightsError
    from dreach.files import io as dio

    monkeypatch.setattr(dio, "MAX_NPZ_INFLATED_BYTES", 64 << 20)
    path = tmp_path / "bomb.npz"
    _zeros_npz(path, 128 << 20)
    assert path.stat().st_size < 1 << 20
    tracemalloc.start()
    try:
        with pytest.raises(WeightsError, match=rf"^{path}: its arrays inflate to 134217\d\d\d bytes; a dreach "
                           r"weights checkpoint holds at most 67108864 \(refused before inflating\)$"):
            dio.read_npz(path, "weights checkpoint")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 4 << 20, peak


def test_an_npy_header_claiming_more_than_its_member_is_refused_before_allocating(tmp_path):
    import io
    import tracemalloc
    import zipfile

    import numpy as np

    from dreach.exceptions import WeightsError
    from dreach.files.io import read_npz

    head = io.BytesIO()
    np.lib.format.write_array_header_1_0(head, {"descr": "<f8", "fortran_order": False, "shape": (1 << 29,)})
    path = tmp_path / "liar.npz"
    with zipfile.ZipFile(path, "w") as zf:
        zf.writestr("w.npy", head.getvalue() + bytes(64))
    tracemalloc.start()
    try:
        with pytest.raises(WeightsError, match=r"'w.npy' claims a 4294967296-byte array in a \d+-byte member"):
            read_npz(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 4 << 20, peak


@pytest.mark.slow
def test_a_small_npz_inflating_to_4_gib_is_refused_before_inflating(tmp_path):
    """The case as found (there a 4 MB file; here ~18 MB, deflated at level 1 to stay fast): the
    8 GiB bound was on the file, not on what it inflates to."""
    import resource
    import tracemalloc

    from dreach.exceptions import WeightsError
    from dreach.files.io import read_npz

    path = tmp_path / "bomb.npz"
    _zeros_npz(path, 4 << 30)
    assert path.stat().st_size < 32 << 20
    rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    tracemalloc.start()
    try:
        with pytest.raises(WeightsError, match=r"its arrays inflate to 4294967\d\d\d bytes; .* at most 3221225472"):
            read_npz(path, "weights checkpoint")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 4 << 20 and resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - rss0 < 64 << 10  # KiB

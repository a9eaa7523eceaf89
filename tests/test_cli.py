"""The CLI turns user errors into one line on stderr and exit code 2."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _dreach(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dreach.cli", *args], capture_output=True, text=True, cwd=ROOT
    )


def test_validate_prints_resolved_spec():
    out = _dreach("validate", "experiments/quickstart.yaml")
    assert out.returncode == 0, out.stderr
    assert "tau_c_ms: 150.0" in out.stdout and "reach_deg: 5.0" in out.stdout


def test_bad_spec_exit_2_one_line_no_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("schedule:\n  - {reward: toward, targets: 1}\n")
    out = _dreach("validate", str(bad))
    assert out.returncode == 2
    assert "Traceback" not in out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and "schedule[0].reward" in lines[0], out.stderr


def test_unknown_command_is_usage_error():
    out = _dreach("no-such-command")
    assert out.returncode == 2 and "Traceback" not in out.stderr


def test_validate_accepts_every_spec_the_project_ships():
    """Comparison specs too (they were refused: comparison: unknown key)."""
    specs = sorted((ROOT / "experiments").glob("*.yaml"))
    comparisons = 0
    for path in specs:
        out = _dreach("validate", str(path.relative_to(ROOT)))
        assert out.returncode == 0, f"{path.name}: {out.stderr}"
        assert "network:" in out.stdout
        comparisons += "\ncomparison:" in out.stdout
    assert comparisons == 5  # rl_vs_snn, rl_vs_snn_graded, rl_vs_snn_small, rl_vs_snn_her(_6dof)


def test_claims_help_is_help():
    out = subprocess.run([sys.executable, "-m", "dreach.sweep.claims", "--help"],
                         capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0 and out.stdout.startswith("usage: python -m dreach.sweep.claims")
    assert "fig8.csv" in out.stdout and out.stderr == ""
    bad = subprocess.run([sys.executable, "-m", "dreach.sweep.claims", "--nope", "x"],
                         capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "--nope: unknown option" in bad.stderr


def test_bench_realtime_help_and_docs_name_every_preset():
    from dreach.cli import NETWORK_PRESET_NAMES
    from dreach.spec import NETWORK_PRESETS

    assert NETWORK_PRESET_NAMES == tuple(NETWORK_PRESETS)
    out = _dreach("bench-realtime", "--help")
    text = " ".join(out.stdout.replace("│", " ").split())
    assert "comma list of network presets: " + ", ".join(NETWORK_PRESETS) in text
    row = next(line for line in (ROOT / "docs/benchmarks.md").read_text().splitlines()
               if line.startswith("| `--preset`"))
    assert all(f"`{p}`" in row for p in NETWORK_PRESETS), row


def test_check_dataset_takes_the_robot_its_sidecar_names(tmp_path):
    import json

    csv = tmp_path / "p3.csv"
    made = _dreach("gen-dataset", "--robot", "panda", "--n", "3", "--seed", "1", "--out", str(csv))
    assert made.returncode == 0, made.stderr
    out = _dreach("check-dataset", str(csv))
    assert out.returncode == 0, out.stderr
    assert "3 rows OK" in out.stdout
    side = json.loads(csv.with_suffix(".json").read_text())
    assert side["robot"] == "panda" and "ur5" not in json.dumps(side["dataset_spec"])
    assert "train" not in side["dataset_spec"] and "test" not in side["dataset_spec"]


def test_gen_dataset_refuses_robot_or_dof_with_spec():
    out = _dreach("gen-dataset", "--spec", "experiments/quickstart.yaml", "--robot", "panda")
    assert out.returncode == 2 and "--robot: not with --spec" in out.stderr
    out = _dreach("evaluate", "--help")
    assert "the spec's" in " ".join(out.stdout.replace("│", " ").split())


def test_nest_banner_goes_to_stderr():
    """stdout is the command's output; NEST's start-up banner is not."""
    code = ("from dreach.snn.nest_backend import import_nest; import_nest(); "
            "import nest; print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "ok" and "N E S T" in out.stderr

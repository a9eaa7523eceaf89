"""The experiment spec: the default preset is the precise one, `paper` the paper's values; bad input is one
line naming file and field."""

from pathlib import Path

import pytest
import yaml

from dreach.exceptions import SpecError
from dreach.spec import ExperimentSpec, NetworkSpec, load_spec, resolved_yaml

ROOT = Path(__file__).resolve().parents[2]


def _write(tmp_path: Path, data) -> Path:
    path = tmp_path / "spec.yaml"
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def test_a_spec_without_network_gets_graded_precise_and_its_loop_rules():
    spec = ExperimentSpec()
    assert spec.network.preset == "graded_precise"
    assert spec.network == NetworkSpec(preset="graded_precise")
    assert (spec.network.resolution_ms, spec.network.subtract.fine_range_deg, spec.network.synapse.b) == (
        0.1, 180.0, 0.05)
    assert spec.network.graded_state is not None and spec.network.graded_state.min_rate_hz == 850.0
    assert (spec.loop.reward_scale_deg, spec.loop.rest_after_hold_steps) == (3.0, 50)
    # a network section without preset is graded_precise's too; a value given wins
    net = ExperimentSpec.model_validate({"network": {"synapse": {"b": 0.1}}}).network
    assert (net.preset, net.subtract.fine_range_deg, net.synapse.b) == ("graded_precise", 180.0, 0.1)


def test_the_nest_backend_takes_the_graded_presets():
    """The NEST backend runs the graded drive and graded_precise's fine block (same rows as the
    engine: tests/snn/test_graded.py), so a spec may name it with any preset."""
    net = NetworkSpec(backend="nest")
    assert net.preset == "graded_precise" and net.subtract.fine_range_deg == 180.0
    assert NetworkSpec(backend="nest", preset="graded").graded_state is not None
    assert NetworkSpec(backend="nest", preset="dreach").graded_state is None


def test_paper_preset_is_the_papers_values():
    spec = ExperimentSpec.model_validate({"network": {"preset": "paper"}})
    net = spec.network
    for nrn in (net.sensory_neuron, net.action_neuron, net.reward_neuron):
        assert (nrn.e_l_mv, nrn.t_ref_ms, nrn.v_th_mv, nrn.v_reset_mv) == (-70.0, 2.0, -55.0, -70.0)
        assert (nrn.tau_syn_ex_ms, nrn.tau_syn_in_ms, nrn.i_e_pa) == (2.0, 2.0, 0.0)
    assert (net.sensory_neuron.c_m_pf, net.sensory_neuron.tau_m_ms) == (100.0, 10.0)
    assert (net.action_neuron.c_m_pf, net.action_neuron.tau_m_ms) == (50.0, 50.0)
    assert (net.reward_neuron.c_m_pf, net.reward_neuron.tau_m_ms) == (50.0, 50.0)
    syn = net.synapse
    assert (syn.w_min, syn.w_max, syn.a_plus, syn.a_minus) == (10.0, 1000.0, 1.2, 1.1)
    assert (syn.tau_plus_ms, syn.tau_c_ms, syn.tau_n_ms, syn.b) == (20.0, 150.0, 10.0, 0.0)
    assert (net.resolution_ms, net.step_ms, net.substeps_per_step) == (0.1, 150.0, 1500)
    m = spec.metrics
    assert (m.reach_deg, m.away_deg, m.hold_steps, m.miss_reset_steps, m.timeout_steps) == (
        5.0, 120.0, 100, 50, 1000)
    assert spec.dataset.position_box_m is None  # the robot's default: the UR5's is the paper's [-0.6, 0.6]


def test_every_committed_spec_validates():
    specs = sorted((ROOT / "experiments").glob("*.yaml"))
    assert specs, "experiments/ holds no spec"
    for path in specs:
        if "comparison" in yaml.safe_load(path.read_text()):  # dreach rl-compare's specs
            from dreach.spec import load_comparison

            load_comparison(path)
        else:
            load_spec(path)


def test_resolved_yaml_round_trips(tmp_path):
    spec = load_spec(ROOT / "experiments" / "quickstart.yaml")
    again = load_spec(_write(tmp_path, resolved_yaml(spec)))
    assert again == spec


@pytest.mark.parametrize(
    "data, where, says",
    [
        ({"schedule": [{"reward": "towards", "targets": 2}, {"reward": "toward", "targets": 1}]},
         "schedule[1].reward", "'towards', 'away' or 'none'"),
        ({"netwrk": {}}, "netwrk", "unknown key"),
        ({"network": {"synapse": {"w_min": 100, "w_max": 10}}}, "network.synapse", "w_min"),
        ({"network": {"action_neuron": {"tau_m_ms": -1}}}, "network.action_neuron.tau_m_ms",
         "greater than 0"),
        ({"network": {"synapse": {"tau_plus_ms": 0.1}}}, "network", "synapse.tau_plus_ms"),
        ({"network": {"resolution_ms": 0.7}}, "network", "must divide step_ms"),
        ({"network": {"populations": {"action": 0}}}, "network.populations.action", "greater than 0"),
        ({"robot": {"kind": "ur5", "dof": 7}}, "robot", "1-6"),
        ({"robot": {"kind": "chain", "dof": 5000}}, "robot.dof", "4096"),
        ({"robot": {"kind": "kuka"}}, "robot.kind", "'ur5', 'chain' or 'urdf'"),
        ({"robot": {"stepping": "dynamic", "still_joints": "keep"}}, "robot.still_joints",
         "'follow' or 'hold'"),
        ({"robot": {"stepping": "dynamic", "position_gain": 2}}, "robot.position_gain",
         "less than or equal to 1"),
        ({"schedule": []}, "schedule", "at least 1"),
        ({"schedule": [{"reward": "towards", "targets": 0}]}, "schedule[0].targets", "greater than 0"),
        ({"schedule": [{"reward": "towards"}]}, "schedule[0]", "exactly one of targets or steps"),
        ({"metrics": {"hold_steps": "many"}}, "metrics.hold_steps", "integer"),
    ],
)
def test_bad_spec_is_one_line_naming_file_and_field(tmp_path, data, where, says):
    path = _write(tmp_path, data)
    with pytest.raises(SpecError) as info:
        load_spec(path)
    msg = str(info.value)
    assert "\n" not in msg
    assert msg.startswith(f"{path}: {where}:"), msg
    assert says in msg, msg


def test_yaml_syntax_error_names_the_line(tmp_path):
    path = _write(tmp_path, "robot:\n  kind: [ur5\n")
    with pytest.raises(SpecError, match=r"spec.yaml: line \d+"):
        load_spec(path)


def test_missing_file(tmp_path):
    with pytest.raises(SpecError, match="not found"):
        load_spec(tmp_path / "nope.yaml")


def test_controlled_joints_is_an_alias_of_dof():
    spec = ExperimentSpec.model_validate({"robot": {"kind": "ur5", "controlled_joints": 3}})
    assert spec.robot.dof == 3


def test_relative_input_paths_are_taken_from_the_spec_files_directory(tmp_path, monkeypatch):
    sub = tmp_path / "specs"
    sub.mkdir()
    path = sub / "s.yaml"
    path.write_text("dataset:\n  train: {path: data/tr.csv}\n  test: {path: /abs/te.csv}\n"
                    "output: {dir: results/x}\n")
    monkeypatch.chdir(tmp_path)
    spec = load_spec(Path("specs/s.yaml"))
    assert spec.dataset.train.path == str(sub / "data/tr.csv")
    assert spec.dataset.test.path == "/abs/te.csv"
    assert spec.output.dir == "results/x"  # like --out: relative to the working directory
    again = _write(tmp_path, resolved_yaml(spec))  # a resolved spec means the same files anywhere
    assert load_spec(again).dataset.train.path == str(sub / "data/tr.csv")

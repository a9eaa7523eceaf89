"""Changes of the arm (a phase's ``perturb``): every kind against hand-computed angles, through the
loop's one sensing and actuation path, and the spec's checks of a change that does not fit."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from tiny import joint_targets

from dreach.arms.ik.targets import TargetSet
from dreach.arms.sim.arm import Arm
from dreach.exceptions import SpecError
from dreach.loop import (
    ActionController,
    IKController,
    Perturbation,
    Phase,
    ReachLoop,
    StepOut,
    closed_loop,
    train_phases,
)
from dreach.loop.results import ADAPT_COLUMNS, TARGET_COLUMNS, StepLog, target_columns
from dreach.loop.schedule import LoopState
from dreach.runs.experiment import run
from dreach.spec import LoopSpec, MetricsSpec, RobotSpec, resolve_input_paths, spec_from_dict


def _loop(controller, dof, phases, targets=None, seeds=(0,), log=None):
    arms = [Arm(RobotSpec(kind="ur5", dof=dof)) for _ in seeds]
    targets = targets or joint_targets([[90.0] * dof])
    loop = ReachLoop(controller, arms, dof, targets, phases, MetricsSpec(), list(seeds),
                     log or StepLog(), LoopSpec())
    loop.reset()
    return loop


def _angles(log, joint):
    steps = log.frame()
    return steps[steps.joint == joint]["angle_deg"].to_numpy()


def _pushing(dof, delta_deg=2.0, n=1):
    ctrl = ActionController(n, dof)
    ctrl.set_action(np.full((n, dof), delta_deg))
    return ctrl


def test_reverse_gain_lock_scale_the_commanded_move():
    """+2 deg per cycle commanded: reversed joint 0 goes -2, gain 0.5 on joint 1 goes +1, the
    locked joint 2 stays, joint 3 is untouched."""
    phase = Phase("p", "none", "towards", steps=5, perturb=(
        Perturbation("reverse", (0,)), Perturbation("gain", (1,), 0.5), Perturbation("lock", (2,))))
    log = StepLog()
    closed_loop(_loop(_pushing(4), 4, [phase], log=log))
    np.testing.assert_allclose(_angles(log, 0), [-2, -4, -6, -8, -10])
    np.testing.assert_allclose(_angles(log, 1), [1, 2, 3, 4, 5])
    np.testing.assert_allclose(_angles(log, 2), [0, 0, 0, 0, 0])
    np.testing.assert_allclose(_angles(log, 3), [2, 4, 6, 8, 10])


def test_gain_above_one_stays_within_the_speed_limit():
    """gain 4 on a 10 deg command asks 40 deg; the UR5 moves 27 deg per 150 ms cycle at most."""
    phase = Phase("p", "none", "towards", steps=2, perturb=(Perturbation("gain", (0,), 4.0),))
    log = StepLog()
    closed_loop(_loop(_pushing(1, 10.0), 1, [phase], log=log))
    np.testing.assert_allclose(_angles(log, 0), [27, 54])


def test_delay_takes_effect_that_many_cycles_late_and_only_in_its_phase():
    """delay 2 on joint 0: the first two cycles' commands are still in flight; with scope phase
    the next phase has no delay and drops what was in flight (joint 1 never delayed)."""
    a = Phase("a", "none", "towards", steps=5, perturb=(Perturbation("delay", (0,), 2),))
    b = Phase("b", "none", "towards", steps=2)
    ctrl = ActionController(1, 2)
    log = StepLog()
    loop = _loop(ctrl, 2, [a, b], log=log)
    moves = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]
    while not loop.finished:
        ctrl.set_action(np.array([[moves[loop.state.step], 1.0]]))
        loop.step()
    # joint 0: cycle k applies the command of cycle k - 2 (none before the first), then phase b
    # applies its own at once: 0, 0, 1, 3, 6 | 12, 19
    np.testing.assert_allclose(_angles(log, 0), [0, 0, 1, 3, 6, 12, 19])
    np.testing.assert_allclose(_angles(log, 1), [1, 2, 3, 4, 5, 6, 7])


class Seeing:
    """Records the angles it is given; moves nothing."""

    name = "seeing"

    def __init__(self):
        self.seen = []

    def step(self, active, angle, target, r_up, r_down, plastic, keep_traces=None):
        self.seen.append(angle.copy())
        z = np.zeros_like(angle)
        return StepOut(z, z.astype(np.int64), z.astype(np.int64), z, z, z)


def test_offset_is_seen_by_the_controller_and_scored_on_the_true_angle():
    """IK controller, offset +10 deg on joint 0, target 30 deg: it drives the reading to 30, so
    the true angle stops at 20 and the row scores the 10 deg it implies (not reached)."""
    phase = Phase("p", "towards", "towards", steps=50, perturb=(Perturbation("offset", (0,), 10.0),))
    loop = _loop(IKController(27.0), 1, [phase], targets=joint_targets([[30.0]]))
    rows = closed_loop(loop).target_rows
    assert loop.state.q[0, 0] == pytest.approx(20.0)
    assert rows[0]["mean_dist_deg"] == pytest.approx(10.0)
    assert rows[0]["reached"] == 0
    assert rows[0]["perturb_kind"] == "offset" and rows[0]["perturb_value"] == "10"
    assert rows[0]["joint_dist_deg"] == "10.000" and rows[0]["target_cycles"] == 50
    seeing = Seeing()
    closed_loop(_loop(seeing, 2, [phase]))
    np.testing.assert_allclose(seeing.seen[0], [[10.0, 0.0]])


def test_noise_is_gaussian_and_keyed_by_the_run_seed():
    """noise 2 deg on joint 1: readings of an arm at rest have mean 0 and SD 2 (400 cycles, 4
    runs: within 0.15 deg and 8 %); the same seed reads the same, alone or beside another run."""
    phase = Phase("p", "none", "towards", steps=400, perturb=(Perturbation("noise", (1,), 2.0),))
    seeing = Seeing()
    closed_loop(_loop(seeing, 2, [phase], seeds=(0, 1, 2, 3)))
    seen = np.array(seeing.seen)  # (400, 4, 2)
    assert np.all(seen[:, :, 0] == 0.0)
    assert abs(seen[:, :, 1].mean()) < 0.15
    assert seen[:, :, 1].std() == pytest.approx(2.0, rel=0.08)
    alone = Seeing()
    closed_loop(_loop(alone, 2, [phase], seeds=(2,)))
    np.testing.assert_array_equal(np.array(alone.seen)[:, 0], seen[:, 2])
    assert not np.array_equal(seen[:, 0, 1], seen[:, 1, 1])


def test_a_neutral_change_gives_the_nominal_rows():
    """gain 1 goes through the perturbed path (sensing, actuation, reward from readings); its
    rows equal the nominal arm's in every column the nominal rows have."""
    targets = joint_targets([[54.0, -20.0], [-27.0, 10.0]])
    plain = [Phase("p", "towards", "towards", 2)]
    neutral = [Phase("p", "towards", "towards", 2, perturb=(Perturbation("gain", (0, 1), 1.0),))]
    logs = [StepLog(), StepLog()]
    rows = [closed_loop(_loop(IKController(27.0), 2, ph, targets=targets, log=lg)).target_rows
            for ph, lg in zip((plain, neutral), logs, strict=True)]
    assert pd.DataFrame(rows[1])[TARGET_COLUMNS].equals(pd.DataFrame(rows[0])[TARGET_COLUMNS])
    assert logs[0].frame().equals(logs[1].frame())
    assert set(rows[1][0]) - set(rows[0][0]) == set(ADAPT_COLUMNS)


def test_delay_state_survives_a_checkpoint():
    """The commands in flight are part of the loop state: a loop restored mid-delay continues
    with the angles of the uninterrupted one."""
    phase = Phase("p", "none", "towards", steps=8, perturb=(Perturbation("delay", (0,), 3),))
    ctrl = _pushing(1, 1.0)
    whole = StepLog()
    closed_loop(_loop(ctrl, 1, [phase], log=whole))
    first = _loop(ctrl, 1, [phase])
    for _ in range(4):
        first.step()
    state = first.state.state_dict()
    assert state["loop/cmd_hist"].shape == (1, 1, 3)
    rest = StepLog()
    arms = [Arm(RobotSpec(kind="ur5", dof=1))]
    loop = ReachLoop(ctrl, arms, 1, joint_targets([[90.0]]), [phase], MetricsSpec(), [0], rest, LoopSpec())
    loop.reset(state=LoopState.from_state(state, arms, 1, loop.targets, [phase], MetricsSpec()))
    closed_loop(loop)
    np.testing.assert_allclose(_angles(rest, 0), _angles(whole, 0)[4:])


def _spec(perturb, dof=3, **phase):
    return {"robot": {"kind": "ur5", "dof": dof},
            "schedule": [{"reward": "towards", "targets": 2},
                         {"reward": "towards", "targets": 2, "perturb": perturb, **phase},
                         {"reward": "towards", "targets": 2}]}


def test_scope_rest_carries_on_and_scope_phase_ends_with_its_phase():
    spec = spec_from_dict(_spec([{"kind": "reverse", "joints": [0]},
                                 {"kind": "gain", "joints": [1], "value": 2, "scope": "phase"}]))
    phases = train_phases(spec)
    assert phases[0].perturb == ()
    assert phases[1].perturb == (Perturbation("reverse", (0,)), Perturbation("gain", (1,), 2.0))
    assert phases[2].perturb == (Perturbation("reverse", (0,)),)
    assert spec.perturbed and not spec_from_dict(_spec([])).perturbed
    assert target_columns(False) == TARGET_COLUMNS


@pytest.mark.parametrize("perturb, field, says", [
    ({"kind": "reverse", "joints": [3]}, "schedule[1].perturb[0].joints", "allowed: 0-2"),
    ({"kind": "gain", "joints": [0], "value": 5}, "schedule[1].perturb[0].value", "0.25-4"),
    ({"kind": "gain", "joints": [0]}, "schedule[1].perturb[0].value", "0.25-4"),
    ({"kind": "lock", "joints": [0], "value": 1}, "schedule[1].perturb[0].value", "takes no value"),
    ({"kind": "delay", "joints": [0], "value": 1.5}, "schedule[1].perturb[0].value", "whole number"),
    ({"kind": "offset", "joints": [0], "value": 91}, "schedule[1].perturb[0].value", "-90-90"),
    ({"kind": "twist", "joints": [0]}, "schedule[1].perturb[0].kind", "'reverse'"),
])
def test_a_change_that_does_not_fit_names_its_field(perturb, field, says):
    with pytest.raises(SpecError) as err:
        spec_from_dict(_spec([perturb]), "adapt.yaml")
    text = str(err.value)
    assert text.startswith(f"adapt.yaml: {field}: ") and says in text and "\n" not in text


def test_cli_refuses_a_joint_not_driven_with_exit_2(tmp_path):
    spec = tmp_path / "bad.yaml"
    spec.write_text("robot: {kind: ur5, dof: 6}\nschedule:\n  - {reward: towards, targets: 1, "
                    "perturb: [{kind: lock, joints: [6]}]}\n")
    proc = subprocess.run([sys.executable, "-m", "dreach.cli", "validate", str(spec)],
                          capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    lines = [ln for ln in (proc.stdout + proc.stderr).splitlines() if ln.strip()]
    assert len(lines) == 1 and "bad.yaml: schedule[0].perturb[0].joints: joint 6 is not driven" in lines[0]


def _tiny_spec(second_phase_perturb):
    data = {"robot": {"kind": "ur5", "dof": 1},
            "dataset": {"train": {"n": 100, "seed": 1, "path": "data/ur5_train.csv"},
                        "test": {"n": 100, "seed": 2, "path": "data/ur5_test.csv"}},
            "network": {"preset": "graded"},
            "schedule": [{"name": "learn", "reward": "towards", "targets": 2},
                         {"name": "rev", "reward": "towards", "targets": 2,
                          "perturb": second_phase_perturb},
                         {"name": "back", "reward": "towards", "targets": 1}],
            "evaluation": {"targets": 1, "baseline": True}, "runs": {"seeds": [0]},
            "output": {"steps_csv": False, "plots": False}}
    return spec_from_dict(resolve_input_paths(data, Path(__file__).resolve().parents[2]))


@pytest.mark.slow
def test_a_noisy_delayed_run_gives_the_same_rows_twice():
    spec = _tiny_spec([{"kind": "noise", "joints": [0], "value": 2},
                       {"kind": "delay", "joints": [0], "value": 3}])
    a, b = (run(spec, None, show_progress=False).targets for _ in range(2))
    assert a.equals(b)
    assert set(a[a.phase == "rev"]["perturb_kind"]) == {"noise;delay"}


@pytest.mark.slow
def test_run_adds_the_frozen_network_and_the_ik_controller_on_the_perturbed_schedule():
    """dreach run on a schedule that changes the arm: the SNN frozen from the change and the IK
    controller run the same schedule; before the change the frozen network's rows are the online
    one's (same initial weights, same targets), and only a perturbed run has the extra columns."""
    spec = _tiny_spec([{"kind": "reverse", "joints": [0], "scope": "phase"}])
    t = run(spec, None, show_progress=False).targets
    assert list(t.columns) == TARGET_COLUMNS + ADAPT_COLUMNS
    got = {(c, p): n for (c, p), n in t.groupby(["controller", "phase"]).size().items()}
    assert got == {("snn", "learn"): 2, ("snn", "rev"): 2, ("snn", "back"): 1, ("snn", "test"): 1,
                   ("ik", "test"): 1, ("snn_frozen", "learn"): 2, ("snn_frozen", "rev"): 2,
                   ("snn_frozen", "back"): 1, ("ik", "learn"): 2, ("ik", "rev"): 2, ("ik", "back"): 1}
    cols = [c for c in TARGET_COLUMNS + ADAPT_COLUMNS if c != "controller"]
    on, off = (t[(t.controller == c) & (t.phase == "learn")][cols].reset_index(drop=True)
               for c in ("snn", "snn_frozen"))
    assert on.equals(off)
    assert set(t[t.phase == "rev"]["perturb_kind"]) == {"reverse"}
    assert set(t[t.phase != "rev"]["perturb_kind"]) == {"none"}
    assert (t[t.controller == "snn_frozen"].query("phase != 'learn'")["reward"] == "none").all()
    ik_rev = t[(t.controller == "ik") & (t.phase == "rev")]
    assert (ik_rev["reached"] == 0).all()  # the nominal model drives the reversed joint away


@pytest.mark.nest
def test_nest_gives_the_numba_rows_through_a_reversed_joint():
    """The online network through a reversed joint on NEST: the rows of the numba engine (reach,
    steps, cycles exactly; distances and errors to the printed digit)."""
    pytest.importorskip("nest", reason="NEST is not installed (the dev extra installs it)")
    base = _tiny_spec([{"kind": "reverse", "joints": [0], "scope": "phase"}])
    rows = {}
    for backend in ("numba", "nest"):
        spec = base.model_copy(update={"network": base.network.model_copy(update={"backend": backend})})
        t = run(spec, None, show_progress=False).targets
        rows[backend] = t[t.controller == "snn"].reset_index(drop=True)
    a, b = rows["numba"], rows["nest"]
    exact = ["phase", "target_id", "reached", "steps_to_reach", "target_cycles", "perturb_kind"]
    pd.testing.assert_frame_equal(a[exact], b[exact])
    for col in ("mean_dist_deg", "ee_pos_err_mm"):
        np.testing.assert_allclose(a[col], b[col], atol=1e-6)


def test_link_scales_the_fk_the_rows_score_against_an_independent_fk():
    """link 1.5 after joint 1 of a 3-joint chain (0.1 m links along z, joint 1 about y): the
    joints reach the dataset's angles, the EE error is what the longer link puts the tool off by.
    The reference: the chain's tool position summed link by link, by hand."""
    from dreach.loop.perturb import ArmChanges

    q = [0.0, 90.0, 0.0]  # joint 1 (about y) bends the rest of the chain onto +x
    targets = TargetSet(np.array([7]), np.array([q]), np.array([[0.2, 0.0, 0.1]]),
                        np.array([[0.0, 0.0, 0.0, 1.0]]))
    phase = Phase("p", "none", "towards", 1, perturb=(Perturbation("link", (1,), 1.5),))
    arms = [Arm(RobotSpec(kind="chain", dof=3))]
    loop = ReachLoop(IKController(27.0), arms, 3, targets, [phase], MetricsSpec(), [0], StepLog(),
                     LoopSpec())
    loop.reset()
    rows = closed_loop(loop).target_rows
    # nominal tool at (0.2, 0, 0.1): base->j1 0.1 up, j1->j2 0.1 along x, j2->tool 0.1 along x;
    # the link after joint 1 (j1 -> j2) at 0.15 m puts it at (0.25, 0, 0.1): 50 mm off
    assert rows[0]["reached"] == 1 and rows[0]["mean_dist_deg"] == 0.0
    assert rows[0]["ee_pos_err_mm"] == pytest.approx(50.0, abs=1e-6)
    robot = arms[0].description
    scaled = ArmChanges([phase], 3).scaled_robot(robot, 0)
    np.testing.assert_allclose(robot.fk_matrix(np.array(q))[:3, 3], [0.2, 0.0, 0.1], atol=1e-12)
    np.testing.assert_allclose(scaled.fk_matrix(np.array(q))[:3, 3], [0.25, 0.0, 0.1], atol=1e-12)
    assert robot.origins[2, 2, 3] == pytest.approx(0.1)  # the nominal description is untouched


def test_link_is_refused_for_dynamic_stepping():
    with pytest.raises(SpecError, match=r"schedule\[1\]\.perturb: link .*stepping: kinematic"):
        spec_from_dict({**_spec([{"kind": "link", "joints": [0], "value": 1.2}]),
                        "robot": {"kind": "chain", "dof": 3, "stepping": "dynamic"}}, "a.yaml")

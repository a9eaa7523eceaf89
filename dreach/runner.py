"""The closed loop of paper Fig. 6: encode, simulate, decode, command the arm, reward, score.

B independent runs (one per seed) step together: one engine call advances every run's
networks by one 150 ms cycle. Each run moves through its own phases and targets at its own pace.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from .baseline import IKBaselineController
from .metrics import ReachTracker, dist_deg, mean_over_joints, sigma_over_joints
from .results import StepLog
from .reward import compute_reward
from .spec import ExperimentSpec, MetricsSpec


@dataclass(frozen=True)
class Phase:
    """One phase as the loop runs it."""

    name: str
    reward: str
    goal: str
    targets: int | None = None
    steps: int | None = None


def train_phases(spec: ExperimentSpec) -> list[Phase]:
    """The spec's schedule as loop phases (names default to train1, train2, ...)."""
    return [
        Phase(p.name or f"train{i + 1}", p.reward, p.resolved_goal, p.targets, p.steps)
        for i, p in enumerate(spec.schedule)
    ]


def eval_phase(spec: ExperimentSpec, n_targets: int, learning: str | None = None) -> Phase:
    """The evaluation phase: every test target once, learning frozen (reward none) or online."""
    learning = learning or spec.evaluation.learning
    return Phase("test", "none" if learning == "frozen" else "towards", "towards", n_targets)


@dataclass(frozen=True)
class TargetSet:
    """Targets of one dataset split: IK joint angles (deg) and tool poses."""

    ids: np.ndarray  # (T,)
    q_deg: np.ndarray  # (T, n_joints)
    pos_m: np.ndarray  # (T, 3)
    quat_xyzw: np.ndarray  # (T, 4)

    @classmethod
    def from_frame(cls, frame, n_joints: int, limit: int | None = None) -> TargetSet:
        """Build from a dataset DataFrame (columns id, x_m, ..., q1_deg ... qN_deg)."""
        frame = frame.iloc[:limit] if limit else frame
        q_cols = [f"q{i + 1}_deg" for i in range(n_joints)]
        return cls(
            ids=frame["id"].to_numpy(dtype=np.int64),
            q_deg=frame[q_cols].to_numpy(dtype=np.float64),
            pos_m=frame[["x_m", "y_m", "z_m"]].to_numpy(dtype=np.float64),
            quat_xyzw=frame[["quat_x", "quat_y", "quat_z", "quat_w"]].to_numpy(dtype=np.float64),
        )

    def __len__(self) -> int:
        return len(self.ids)


@dataclass
class StepOut:
    """What a controller did in one cycle, per run and joint."""

    delta_deg: np.ndarray
    s_up: np.ndarray
    s_down: np.ndarray
    dopamine: np.ndarray
    w_mean_up: np.ndarray
    w_mean_down: np.ndarray


class SNNController:
    """The paper's controller: the per-joint dopamine-STDP networks (numba or NEST engine)."""

    name = "snn"

    def __init__(self, networks, weights_every: int | None = None) -> None:
        self.networks = networks
        # weight means for the step log every this many cycles (NaN between): 1 on the numba
        # engine, where they are free; the NEST backend asks for fewer (``weights_every``)
        self.weights_every = weights_every or getattr(networks, "weights_every", 1)
        self._cycles = 0

    def step(self, angle_deg, target_deg, reward_up, reward_down, plastic) -> StepOut:
        """One cycle of every run's networks; dtheta = gain * (S_up - S_down)."""
        res = self.networks.step(angle_deg, target_deg, reward_up, reward_down, plastic)
        if self._cycles % self.weights_every == 0:
            w_up, w_down = self.networks.weight_means()
        else:
            w_up = w_down = np.full(res.delta_deg.shape, np.nan)
        self._cycles += 1
        return StepOut(
            res.delta_deg, res.s_up, res.s_down, res.dopamine.sum(axis=-1), w_up, w_down
        )


class IKController:
    """The classical baseline (paper's contrast): IK per target, each joint moved toward its IK
    angle at the arm's top speed (:class:`dreach.baseline.IKBaselineController`)."""

    name = "ik"

    def __init__(self, max_step_deg: float) -> None:
        self.baseline = IKBaselineController(max_step_deg)

    def step(self, angle_deg, target_deg, reward_up, reward_down, plastic) -> StepOut:
        """One speed-limited step toward the IK solution (no network, no learning)."""
        delta = self.baseline.act(angle_deg, target_deg) - angle_deg
        zeros = np.zeros_like(delta)
        return StepOut(delta, zeros.astype(np.int64), zeros.astype(np.int64), zeros, zeros, zeros)


class Pacer:
    """Paces each control cycle to the wall clock (the way a robot is driven) and counts overruns.

    Deadlines are absolute (start + k * period), so a late cycle does not shift the later ones.
    """

    def __init__(self, period_s: float, clock=time.perf_counter, sleep=time.sleep) -> None:
        self.period_s = period_s
        self._clock = clock
        self._sleep = sleep
        self.cycles = 0
        self.overruns = 0
        self.max_late_s = 0.0
        self._start: float | None = None

    def tick(self) -> None:
        """Call once per finished cycle: sleeps until the cycle's deadline, or records an overrun."""
        now = self._clock()
        if self._start is None:
            self._start = now - self.period_s  # the first cycle started one period ago
        self.cycles += 1
        deadline = self._start + self.cycles * self.period_s
        if now > deadline:
            self.overruns += 1
            self.max_late_s = max(self.max_late_s, now - deadline)
        else:
            self._sleep(deadline - now)

    def stats(self) -> dict:
        """Cycles run, cycles that overran their budget, worst lateness (ms)."""
        return {"cycles": self.cycles, "overruns": self.overruns,
                "max_late_ms": round(1000.0 * self.max_late_s, 3),
                "period_ms": 1000.0 * self.period_s}


@dataclass
class LoopResult:
    """Rows of every finished target, and whether the loop was interrupted."""

    target_rows: list[dict] = field(default_factory=list)
    interrupted: bool = False
    steps: int = 0


def _rot_err_deg(q_a: np.ndarray, q_b: np.ndarray) -> float:
    """Angle (deg) of the rotation between two unit quaternions (x, y, z, w)."""
    dot = abs(float(np.dot(q_a / np.linalg.norm(q_a), q_b / np.linalg.norm(q_b))))
    return float(np.degrees(2.0 * np.arccos(min(1.0, dot))))


def closed_loop(
    controller,
    arms: list,
    dof: int,
    targets: TargetSet,
    phases: list[Phase],
    metrics: MetricsSpec,
    seeds: list[int],
    step_log: StepLog,
    on_step=None,
    pacer: Pacer | None = None,
) -> LoopResult:
    """Run ``phases`` for every run (one arm and seed each) and score every target.

    Args:
        controller: an object with ``name`` and ``step(angle, target, r_up, r_down, plastic)``.
        arms: one Arm per run; the first ``dof`` joints are driven, the others sit at the IK angle.
        dof: joints driven by the controller.
        targets: the targets, taken in order (and cyclically) across the phases.
        phases: the schedule; each run moves to the next phase when its length is used up.
        metrics: the reach rules.
        seeds: one per run (only used to label rows).
        step_log: receives one row per run, step and joint.
        on_step: optional callback ``(n_done_targets, step)`` for progress display.
        pacer: optional :class:`Pacer` that holds every cycle to the wall clock.
    """
    n_runs = len(arms)
    n_full = arms[0].n_joints
    result = LoopResult()
    q = np.zeros((n_runs, n_full))
    for b, arm in enumerate(arms):
        q[b] = arm.reset()
    target_full = np.zeros((n_runs, n_full))
    target_ix = np.zeros(n_runs, dtype=np.int64)
    ptr = np.zeros(n_runs, dtype=np.int64)
    phase_ix = np.zeros(n_runs, dtype=np.int64)
    done_in_phase = np.zeros(n_runs, dtype=np.int64)
    steps_in_phase = np.zeros(n_runs, dtype=np.int64)
    step_in_target = np.zeros(n_runs, dtype=np.int64)
    seq = np.zeros(n_runs, dtype=np.int64)
    finished = np.zeros(n_runs, dtype=bool)
    prev_dist = np.zeros((n_runs, dof))
    reward_up = np.zeros((n_runs, dof))
    reward_down = np.zeros((n_runs, dof))
    tracker = ReachTracker(n_runs, metrics)
    seeds_arr = np.asarray(seeds, dtype=np.int64)
    # per-phase labels as arrays, indexed by each run's phase (finished runs keep their last one)
    phase_name = np.array([p.name for p in phases], dtype=object)
    phase_reward = np.array([p.reward for p in phases], dtype=object)
    phase_goal = np.array([p.goal for p in phases], dtype=object)
    n_done = 0

    def goal_of(b: int) -> str:
        return phases[phase_ix[b]].goal

    def set_target(b: int) -> None:
        tix = int(ptr[b] % len(targets))
        target_ix[b] = tix
        target_full[b] = targets.q_deg[tix]
        q[b, dof:] = target_full[b, dof:]  # joints the network does not drive sit at their IK angle
        arms[b].set_joint_angles_deg(q[b])
        prev_dist[b] = np.abs(q[b, :dof] - target_full[b, :dof])
        reward_up[b] = 0.0
        reward_down[b] = 0.0
        step_in_target[b] = 0
        tracker.restart(np.arange(n_runs) == b, goal_of(b))

    def record_target(b: int, reached: bool, steps_to_reach: float) -> None:
        nonlocal n_done
        phase = phases[phase_ix[b]]
        dist = dist_deg(q[b, :dof], target_full[b, :dof])
        pos, quat = arms[b].fk_deg(q[b])
        tix = target_ix[b]
        result.target_rows.append({
            "controller": controller.name,
            "seed": int(seeds_arr[b]),
            "phase": phase.name,
            "reward": phase.reward,
            "goal": phase.goal,
            "target_id": int(targets.ids[tix]),
            "dof": dof,
            "reached": int(reached),
            "steps_to_reach": steps_to_reach,
            "mean_dist_deg": float(mean_over_joints(dist)),
            "sigma_deg": float(sigma_over_joints(dist)),
            "ee_pos_err_mm": 1000.0 * float(np.linalg.norm(pos - targets.pos_m[tix])),
            "ee_rot_err_deg": _rot_err_deg(quat, targets.quat_xyzw[tix]),
        })
        seq[b] += 1
        n_done += 1

    def next_phase(b: int) -> bool:
        reward_up[b] = 0.0  # a reward earned under the old phase's function is not delivered
        reward_down[b] = 0.0
        phase_ix[b] += 1
        done_in_phase[b] = 0
        steps_in_phase[b] = 0
        if phase_ix[b] >= len(phases):
            finished[b] = True
            return False
        return True

    for b in range(n_runs):
        set_target(b)

    step = 0
    try:
        while not finished.all():
            active = ~finished
            live = np.minimum(phase_ix, len(phases) - 1)
            kinds = phase_reward[live]
            plastic = active & (kinds != "none")
            angle = q[:, :dof]
            target = target_full[:, :dof]
            out = controller.step(angle, target, reward_up, reward_down, plastic)
            for b in np.flatnonzero(active):
                cmd = q[b].copy()
                cmd[:dof] = q[b, :dof] + out.delta_deg[b]
                q[b] = arms[b].command(cmd)
            dist = dist_deg(q[:, :dof], target)
            step_log.add(
                {
                    "controller": np.full(active.sum(), controller.name, dtype=object),
                    "seed": seeds_arr[active],
                    "phase": phase_name[live[active]],
                    "reward": kinds[active],
                    "goal": phase_goal[live[active]],
                    "target_id": targets.ids[target_ix[active]],
                    "step": step_in_target[active],
                    "_seq": seq[active],
                },
                {
                    "angle_deg": q[active, :dof],
                    "target_deg": target[active],
                    "dist_deg": dist[active],
                    "dopamine": out.dopamine[active],
                    "s_up": out.s_up[active],
                    "s_down": out.s_down[active],
                    "w_mean_up": out.w_mean_up[active],
                    "w_mean_down": out.w_mean_down[active],
                },
            )
            # Reward of this cycle, delivered to the reward populations during the next one.
            reward_up[:] = 0.0
            reward_down[:] = 0.0
            for kind in set(kinds[active].tolist()):
                rows = active & (kinds == kind)
                r = compute_reward(
                    kind, prev_dist[rows], dist[rows], out.s_up[rows], out.s_down[rows]
                )
                reward_up[rows] = r.reward_up
                reward_down[rows] = r.reward_down
            prev_dist[:] = dist
            done = tracker.update(mean_over_joints(dist), sigma_over_joints(dist))
            step_in_target[active] += 1
            steps_in_phase[active] += 1
            for b in np.flatnonzero(active):
                phase = phases[phase_ix[b]]
                target_done = bool(done[b])
                if target_done:
                    record_target(b, bool(tracker.reached[b]), float(tracker.steps_to_reach[b]))
                    done_in_phase[b] += 1
                    ptr[b] += 1
                phase_over = (phase.targets is not None and done_in_phase[b] >= phase.targets) or (
                    phase.steps is not None and steps_in_phase[b] >= phase.steps
                )
                if phase_over and not target_done:
                    record_target(b, False, float("nan"))  # cut by the phase; the target carries on
                if phase_over and not next_phase(b):
                    continue
                if target_done:
                    set_target(b)
                elif phase_over:
                    tracker.restart(np.arange(n_runs) == b, goal_of(b))
                    step_in_target[b] = 0
            step += 1
            result.steps = step
            if on_step is not None:
                on_step(n_done, step)
            if pacer is not None:
                pacer.tick()
    except KeyboardInterrupt:
        result.interrupted = True
    return result


def planned_targets(phases: list[Phase], n_runs: int) -> int | None:
    """Targets the loop will score, if every phase is measured in targets."""
    if any(p.targets is None for p in phases):
        return None
    return n_runs * sum(p.targets for p in phases)

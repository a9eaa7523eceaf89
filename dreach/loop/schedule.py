"""Where each run is: its phases, its target, its counters (all (B,) arrays), and the state the
loop carries from one cycle to the next (what a checkpoint saves)."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..arms.ik.targets import TargetSet
from ..jit import kernel
from ..spec import ExperimentSpec, MetricsSpec
from .metrics import EEThresholdTracker, ReachTracker
from .perturb import Perturbation, phase_changes
from .reward import REWARD_CODE


@dataclass(frozen=True)
class Phase:
    """One phase as the loop runs it."""

    name: str
    reward: str
    goal: str
    targets: int | None = None
    steps: int | None = None
    perturb: tuple[Perturbation, ...] = ()  # the changes of the arm in force during it


def train_phases(spec: ExperimentSpec) -> list[Phase]:
    """The spec's schedule as loop phases (names default to train1, train2, ...)."""
    changes = phase_changes(spec.schedule)
    return [
        Phase(p.name or f"train{i + 1}", p.reward, p.resolved_goal, p.targets, p.steps, changes[i])
        for i, p in enumerate(spec.schedule)
    ]


def frozen_phases(spec: ExperimentSpec) -> list[Phase]:
    """The schedule with learning frozen (reward none, goals kept) from the first phase that
    changes the arm on: the network that meets the changes with the weights it had before."""
    phases, first = train_phases(spec), next((i for i, p in enumerate(spec.schedule) if p.perturb),
                                             len(spec.schedule))
    return [p if i < first else replace(p, reward="none") for i, p in enumerate(phases)]


def eval_phase(spec: ExperimentSpec, n_targets: int, learning: str | None = None) -> Phase:
    """The evaluation phase: every test target once, learning frozen (reward none) or online."""
    learning = learning or spec.evaluation.learning
    return Phase("test", "none" if learning == "frozen" else "towards", "towards", n_targets)


@kernel
def count_steps(rows, target_done, over, step_in_target, steps_in_phase, done_in_phase, ptr,
                phase_ix, phase_targets, phase_steps) -> None:
    """Count one step of every run in ``rows`` (B,) bool (and its target, where
    ``target_done``) in :class:`Schedule`'s counters; ``over`` (B,) bool: whether its phase is
    used up (its targets or its steps; a length of -1 is not measured that way)."""
    for b in range(rows.shape[0]):
        if not rows[b]:
            continue
        step_in_target[b] += 1
        steps_in_phase[b] += 1
        if target_done[b]:
            done_in_phase[b] += 1
            ptr[b] += 1
        p = min(phase_ix[b], phase_targets.shape[0] - 1)
        over[b] = ((phase_targets[p] >= 0 and done_in_phase[b] >= phase_targets[p])
                   or (phase_steps[p] >= 0 and steps_in_phase[b] >= phase_steps[p]))


class Schedule:
    """Where each run is in its phases: phase, target pointer and counters, all (B,) arrays.

    Each run moves to its next phase when the current one's length (targets or steps) is used up,
    at its own pace; ``finished`` runs wait. :meth:`state_dict` is what a checkpoint saves.
    """

    ARRAYS = ("phase_ix", "ptr", "done_in_phase", "steps_in_phase", "step_in_target", "seq",
              "finished")

    def __init__(self, phases: list[Phase], n_runs: int) -> None:
        self.phases = phases
        for name in self.ARRAYS[:-1]:
            setattr(self, name, np.zeros(n_runs, dtype=np.int64))
        self.finished = np.zeros(n_runs, dtype=bool)
        self._name = np.array([p.name for p in phases], dtype=object)
        self._reward = np.array([p.reward for p in phases], dtype=object)
        self._goal = np.array([p.goal for p in phases], dtype=object)
        # each phase's length in targets or in steps (-1: not measured that way)
        self._targets = np.array([-1 if p.targets is None else p.targets for p in phases], dtype=np.int64)
        self._steps = np.array([-1 if p.steps is None else p.steps for p in phases], dtype=np.int64)
        self._reward_code = np.array([REWARD_CODE[p.reward] for p in phases], dtype=np.int64)
        # per phase: whether it or a later phase learns (a reward other than none)
        self._learns_later = np.logical_or.accumulate((self._reward != "none")[::-1])[::-1]

    def phase(self, b: int) -> Phase:
        """Run ``b``'s current phase (its last one once finished)."""
        return self.phases[min(int(self.phase_ix[b]), len(self.phases) - 1)]

    def labels(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Phase name, reward and goal of the runs in ``rows`` (bool mask)."""
        live = np.minimum(self.phase_ix, len(self.phases) - 1)[rows]
        return self._name[live], self._reward[live], self._goal[live]

    def rewards(self) -> np.ndarray:
        """(B,) reward function of every run's current phase."""
        return self._reward[np.minimum(self.phase_ix, len(self.phases) - 1)]

    def learns_from_now(self) -> np.ndarray:
        """(B,) whether the run's current phase or a later one has a reward other than none."""
        return self._learns_later[np.minimum(self.phase_ix, len(self.phases) - 1)]

    def count_steps(self, rows: np.ndarray, target_done: np.ndarray) -> np.ndarray:
        """Count one step of every run in ``rows`` (and its target where ``target_done``), both
        (B,) bools; returns (B,) bools: the runs whose phase is used up."""
        over = np.zeros(len(self.finished), dtype=bool)
        count_steps(np.asarray(rows, dtype=bool), np.asarray(target_done, dtype=bool), over,
                    *self.counters())
        return over

    def counters(self) -> tuple[np.ndarray, ...]:
        """What :func:`count_steps` takes after the runs, their targets' ends and ``over``: the
        counters (updated in place) and each phase's length in targets and in steps."""
        return (self.step_in_target, self.steps_in_phase, self.done_in_phase, self.ptr,
                self.phase_ix, self._targets, self._steps)

    def reward_codes(self) -> np.ndarray:
        """(B,) :data:`~dreach.loop.reward.REWARD_CODE` of every run's current phase's reward."""
        return self._reward_code[np.minimum(self.phase_ix, len(self.phases) - 1)]

    def next_phase(self, b: int) -> bool:
        """Move run ``b`` to its next phase; False (and finished) when there is none."""
        self.phase_ix[b] += 1
        self.done_in_phase[b] = 0
        self.steps_in_phase[b] = 0
        self.finished[b] = self.phase_ix[b] >= len(self.phases)
        return not self.finished[b]

    def state_dict(self) -> dict[str, np.ndarray]:
        """The counters (copies)."""
        return {k: getattr(self, k).copy() for k in self.ARRAYS}

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict`."""
        for k in self.ARRAYS:
            getattr(self, k)[...] = np.asarray(d[k])


@dataclass
class LoopState:
    """Everything the loop carries from one cycle to the next, per run: the resume state."""

    schedule: Schedule
    tracker: ReachTracker
    q: np.ndarray  # (B, n_joints) arm angles [deg]
    target_full: np.ndarray  # (B, n_joints) IK angles of each run's target [deg]
    target_ix: np.ndarray  # (B,) row of the target in the TargetSet
    prev_dist: np.ndarray  # (B, dof) distance before the last move [deg]
    reward_up: np.ndarray  # (B, dof) dopamine for the next cycle
    reward_down: np.ndarray
    joint_tracker: ReachTracker  # the reach rules on each joint's own distance, (B * dof) runs
    rested: np.ndarray  # (B, dof) bool: the joint has held its target long enough to stop learning
    step: int = 0
    # per run: the first step of the target from which the EE stays within 50 / 10 / 5 mm
    ee_tracker: EEThresholdTracker | None = None
    # (B, dof, max delay) the commands of the last cycles, for a delayed joint (ArmChanges)
    cmd_hist: np.ndarray | None = None
    ARRAYS = ("q", "target_full", "target_ix", "prev_dist", "reward_up", "reward_down", "rested")

    @classmethod
    def start(cls, arms: list, dof: int, targets: TargetSet, phases: list[Phase],
              metrics: MetricsSpec) -> LoopState:
        """Arms at their start pose, every run on its first target."""
        n, n_full = len(arms), arms[0].n_joints
        st = cls(Schedule(phases, n), ReachTracker(n, metrics), np.array([a.reset() for a in arms]),
                 np.zeros((n, n_full)), np.zeros(n, dtype=np.int64), np.zeros((n, dof)),
                 np.zeros((n, dof)), np.zeros((n, dof)), ReachTracker(n * dof, metrics),
                 np.zeros((n, dof), dtype=bool))
        st.ee_tracker = EEThresholdTracker(n)
        st.cmd_hist = np.zeros((n, dof, max_delay(phases)))
        for b in range(n):
            st.set_target(b, arms, targets)
        return st

    def set_target(self, b: int, arms: list, targets: TargetSet) -> None:
        """Run ``b`` takes its next target (cyclically); undriven joints sit at their IK angle."""
        dof = self.prev_dist.shape[1]
        tix = int(self.schedule.ptr[b] % len(targets))
        self.target_ix[b] = tix
        self.target_full[b] = targets.q_deg[tix]
        self.q[b, dof:] = self.target_full[b, dof:]
        arms[b].set_joint_angles_deg(self.q[b])
        self.q[b] = arms[b].joint_angles_deg()  # as the arm holds them (within its limits)
        arms[b].show_target(targets.pos_m[tix], targets.quat_xyzw[tix])  # GUI marker (else no-op)
        self.prev_dist[b] = np.abs(self.q[b, :dof] - self.target_full[b, :dof])
        self.reward_up[b] = self.reward_down[b] = 0.0
        self.schedule.step_in_target[b] = 0
        self.restart_trackers(b, self.schedule.phase(b).goal)

    def restart_run(self, b: int, arms: list, targets: TargetSet, target_ix: int,
                    keep_pose: bool = False) -> None:
        """Run ``b`` starts its phases again on target row ``target_ix`` (an episode), its arm
        back at the start pose unless ``keep_pose``."""
        sched = self.schedule
        sched.phase_ix[b] = sched.done_in_phase[b] = sched.steps_in_phase[b] = 0
        sched.finished[b] = False
        sched.ptr[b] = int(target_ix)
        if not keep_pose:
            self.q[b] = arms[b].reset()
        self.set_target(b, arms, targets)

    def restart_trackers(self, b: int, goal: str) -> None:
        """Run ``b``'s arm tracker and its joints' trackers start counting a target afresh."""
        self.tracker.restart(self._only(b), goal)
        self.joint_tracker.restart(np.repeat(self._only(b), self.prev_dist.shape[1]), goal)
        self.rested[b] = False
        if self.ee_tracker is not None:
            self.ee_tracker.restart(self._only(b))

    def end_phase(self, b: int) -> bool:
        """Run ``b`` leaves its phase (a reward earned under it is not delivered); False if done."""
        self.reward_up[b] = self.reward_down[b] = 0.0
        return self.schedule.next_phase(b)

    def _only(self, b: int) -> np.ndarray:
        return np.arange(len(self.q)) == b

    def state_dict(self) -> dict[str, np.ndarray]:
        """Arrays of the loop, its schedule and tracker under prefixes (copies)."""
        d = {f"loop/{k}": getattr(self, k).copy() for k in self.ARRAYS}
        d["loop/step"] = np.array(self.step, dtype=np.int64)
        d.update({f"schedule/{k}": v for k, v in self.schedule.state_dict().items()})
        d.update({f"tracker/{k}": v for k, v in self.tracker.state_dict().items()})
        d.update({f"joint_tracker/{k}": v for k, v in self.joint_tracker.state_dict().items()})
        d.update({f"ee_tracker/{k}": v for k, v in self.ee_tracker.state_dict().items()})
        if self.cmd_hist is not None and self.cmd_hist.size:  # (only a run with a delay has it)
            d["loop/cmd_hist"] = self.cmd_hist.copy()
        return d

    @classmethod
    def from_state(cls, d: dict, arms: list, dof: int, targets: TargetSet, phases: list[Phase],
                   metrics: MetricsSpec) -> LoopState:
        """The loop as :meth:`state_dict` left it; the arms are put back where they were."""
        st = cls.start(arms, dof, targets, phases, metrics)
        for k in cls.ARRAYS:
            getattr(st, k)[...] = np.asarray(d[f"loop/{k}"])
        st.step = int(np.asarray(d["loop/step"]))
        if "loop/cmd_hist" in d:
            st.cmd_hist[...] = np.asarray(d["loop/cmd_hist"])
        st.schedule.load_state_dict({k: d[f"schedule/{k}"] for k in Schedule.ARRAYS})
        for name in ("tracker", "joint_tracker", "ee_tracker"):
            if name == "ee_tracker" and not any(k.startswith("ee_tracker/") for k in d):
                continue  # (a checkpoint written before it: its target's columns start afresh)
            getattr(st, name).load_state_dict({k.removeprefix(f"{name}/"): v for k, v in d.items()
                                               if k.startswith(f"{name}/")})
        for b, arm in enumerate(arms):
            arm.set_joint_angles_deg(st.q[b])
            arm.show_target(targets.pos_m[st.target_ix[b]], targets.quat_xyzw[st.target_ix[b]])
        return st


def max_delay(phases: list[Phase]) -> int:
    """The longest delay [cycles] of any driven joint in any phase (0: no phase delays)."""
    delays = [0]
    for phase in phases:
        per_joint: dict[int, int] = {}
        for p in phase.perturb:
            if p.kind == "delay":
                for j in p.joints:
                    per_joint[j] = per_joint.get(j, 0) + int(p.value)
        delays += per_joint.values()
    return max(delays)


def planned_targets(phases: list[Phase], n_runs: int) -> int | None:
    """Targets the loop will score, if every phase is measured in targets."""
    if any(p.targets is None for p in phases):
        return None
    return n_runs * sum(p.targets for p in phases)

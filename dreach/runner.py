"""The closed loop of paper Fig. 6: encode, simulate, decode, command the arm, reward, score.

B independent runs (one per seed) step together, each through its own phases and targets at its
own pace (:class:`Schedule`); a run that has finished waits without being stepped, so its rows do
not depend on its batch-mates. The :class:`LoopState` between two cycles is what a checkpoint saves.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from .arm.env import command_arms
from .baseline import IKBaselineController
from .batch import RunNetworks
from .io import Interrupted
from .metrics import ReachTracker, dist_deg, ee_errors, mean_over_joints, sigma_over_joints
from .results import PATHWAY_COLUMNS, StepLog, pathway_means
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
    """What a controller did in one cycle, per run and joint (inactive runs: zeros)."""

    delta_deg: np.ndarray
    s_up: np.ndarray
    s_down: np.ndarray
    dopamine: np.ndarray
    w_mean_up: np.ndarray
    w_mean_down: np.ndarray


class Controller(Protocol):
    """What the loop drives: one cycle of every active run from its angles, targets and rewards."""

    name: str

    def step(self, active: np.ndarray, angle_deg: np.ndarray, target_deg: np.ndarray,
             reward_up: np.ndarray, reward_down: np.ndarray, plastic: np.ndarray,
             keep_traces: np.ndarray | None = None) -> StepOut:
        """Args: active: (B,) bool; plastic: (B,) or per joint (B, dof) bool; the others
        (B, dof) in [deg] or dopamine levels; keep_traces: (B,) bool, False for a run that never
        learns again (its networks may skip their eligibility traces; None: all keep them)."""


class SNNController:
    """The paper's controller: the per-joint dopamine-STDP networks (numba or NEST engine).

    With :class:`~dreach.batch.RunNetworks` (a cycle counter per run) only active runs are stepped;
    a single batched engine (NEST) steps every run, waiting ones with learning off.
    """

    name = "snn"

    def __init__(self, networks, weights_every: int | None = None, log_weights: bool = True) -> None:
        self.networks = networks
        # weight means for the step log every this many cycles (NaN between): 1 on the numba
        # engine, where they are cheap; the NEST backend asks for fewer (``weights_every``)
        self.weights_every = weights_every or getattr(networks, "weights_every", 1)
        # False: no step log reads them, so they are never computed (NaN)
        self.log_weights = log_weights
        self._cycles = 0

    def step(self, active, angle_deg, target_deg, reward_up, reward_down, plastic,
             keep_traces=None) -> StepOut:
        """One cycle of the runs' networks; dtheta = gain * (S_up - S_down). ``keep_traces``
        reaches the numba engine only (NEST keeps its traces; the results are the same)."""
        # (counted on the networks' own cycle counter where they have one: it goes on across
        # stages and is checkpointed)
        log_weights = self.log_weights and \
            getattr(self.networks, "cycle", self._cycles) % self.weights_every == 0
        if isinstance(self.networks, RunNetworks):
            res = self.networks.step(angle_deg, target_deg, reward_up, reward_down, plastic, active,
                                     keep_traces=keep_traces)
        else:
            act = np.asarray(active, dtype=bool)
            res = self.networks.step(angle_deg, target_deg, reward_up, reward_down,
                                     plastic & (act[:, None] if np.ndim(plastic) == 2 else act))
        if log_weights:
            w_up, w_down = self.networks.weight_means()
        else:
            w_up = w_down = np.full(res.delta_deg.shape, np.nan)
        self._cycles += 1
        return StepOut(res.delta_deg, res.s_up, res.s_down, res.dopamine.sum(axis=-1), w_up, w_down)

    def pathway_means(self, active: np.ndarray) -> np.ndarray:
        """(B, dof, 4) mean weight of each sensory -> action pathway after the last cycle, read
        per run (:meth:`dreach.batch.RunNetworks.pathway_means`); inactive runs: zeros."""
        if isinstance(self.networks, RunNetworks):
            return self.networks.pathway_means(active)
        return np.where(np.asarray(active, dtype=bool)[:, None, None],
                        pathway_means(np.asarray(self.networks.weights())), 0.0)


class IKController:
    """The classical baseline (paper's contrast): IK per target, each joint moved toward its IK
    angle at the arm's top speed (:class:`dreach.baseline.IKBaselineController`)."""

    name = "ik"

    def __init__(self, max_step_deg: float) -> None:
        self.baseline = IKBaselineController(max_step_deg)

    def step(self, active, angle_deg, target_deg, reward_up, reward_down, plastic,
             keep_traces=None) -> StepOut:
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
        done = rows & target_done
        self.step_in_target[rows] += 1
        self.steps_in_phase[rows] += 1
        self.done_in_phase[done] += 1
        self.ptr[done] += 1
        live = np.minimum(self.phase_ix, len(self.phases) - 1)
        n_targets, n_steps = self._targets[live], self._steps[live]
        return rows & (((n_targets >= 0) & (self.done_in_phase >= n_targets))
                       | ((n_steps >= 0) & (self.steps_in_phase >= n_steps)))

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
        arms[b].show_target(targets.pos_m[tix], targets.quat_xyzw[tix])  # GUI marker (else no-op)
        self.prev_dist[b] = np.abs(self.q[b, :dof] - self.target_full[b, :dof])
        self.reward_up[b] = self.reward_down[b] = 0.0
        self.schedule.step_in_target[b] = 0
        self.restart_trackers(b, self.schedule.phase(b).goal)

    def restart_trackers(self, b: int, goal: str) -> None:
        """Run ``b``'s arm tracker and its joints' trackers start counting a target afresh."""
        self.tracker.restart(self._only(b), goal)
        self.joint_tracker.restart(np.repeat(self._only(b), self.prev_dist.shape[1]), goal)
        self.rested[b] = False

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
        return d

    @classmethod
    def from_state(cls, d: dict, arms: list, dof: int, targets: TargetSet, phases: list[Phase],
                   metrics: MetricsSpec) -> LoopState:
        """The loop as :meth:`state_dict` left it; the arms are put back where they were."""
        st = cls.start(arms, dof, targets, phases, metrics)
        for k in cls.ARRAYS:
            getattr(st, k)[...] = np.asarray(d[f"loop/{k}"])
        st.step = int(np.asarray(d["loop/step"]))
        st.schedule.load_state_dict({k: d[f"schedule/{k}"] for k in Schedule.ARRAYS})
        for name in ("tracker", "joint_tracker"):
            getattr(st, name).load_state_dict({k.removeprefix(f"{name}/"): v for k, v in d.items()
                                               if k.startswith(f"{name}/")})
        for b, arm in enumerate(arms):
            arm.set_joint_angles_deg(st.q[b])
            arm.show_target(targets.pos_m[st.target_ix[b]], targets.quat_xyzw[st.target_ix[b]])
        return st


@dataclass
class LoopResult:
    """Rows of every target finished in this call, and whether (and how) the loop was stopped.

    ``interrupted`` with ``clean`` True: stopped between two cycles (the state is consistent
    and can be checkpointed); False: an exception cut a cycle short.
    """

    target_rows: list[dict] = field(default_factory=list)
    interrupted: bool = False
    clean: bool = True
    steps: int = 0
    state: LoopState | None = None
    signum: int | None = None


def target_row(controller: str, seed: int, phase: Phase, target_id: int, dof: int, reached: bool,
               steps_to_reach: float, q_deg: np.ndarray, target_deg: np.ndarray,
               pose: tuple[np.ndarray, np.ndarray], target_pose: tuple[np.ndarray, np.ndarray]) -> dict:
    """One targets.csv row: how the target ended and the joint and end-effector errors left."""
    dist = dist_deg(q_deg[:dof], target_deg[:dof])
    pos_err_mm, rot_err_deg = ee_errors(*pose, *target_pose)
    return {"controller": controller, "seed": seed, "phase": phase.name, "reward": phase.reward,
            "goal": phase.goal, "target_id": target_id, "dof": dof, "reached": int(reached),
            "steps_to_reach": steps_to_reach, "mean_dist_deg": float(mean_over_joints(dist)),
            "sigma_deg": float(sigma_over_joints(dist)), "ee_pos_err_mm": pos_err_mm,
            "ee_rot_err_deg": rot_err_deg}


def closed_loop(controller, arms: list, dof: int, targets: TargetSet, phases: list[Phase],
                metrics: MetricsSpec, seeds: list[int], recorder: StepLog, *,
                state: LoopState | None = None, on_step=None, pacer: Pacer | None = None,
                stop=None, on_boundary=None, reward_scale_deg: float | None = None,
                rest_after_hold_steps: int | None = None, learns_after: bool = True) -> LoopResult:
    """Run ``phases`` for every run (one arm and seed each) and score every target.

    Per cycle: the controller steps the active runs, the arms move (driven joints only), the
    recorder gets one row per run and joint, each run's reward for the next cycle is computed
    from its phase's function, the tracker counts the step, and the schedule moves each run to
    its next target or phase (a phase cut by its step count scores the target it cuts).

    Args:
        controller: a :class:`Controller`. arms: one Arm per run. dof: joints driven.
        targets: taken in order (and cyclically) across the phases. seeds: one per run (labels).
        recorder: receives step rows (``add``) and target rows (``add_target``).
        state: continue from this :class:`LoopState` (a checkpoint) instead of the start.
        on_step: ``(n_done, step)`` after every cycle (progress). pacer: holds cycles to the clock.
        stop: truthy when the loop should end after the current cycle (a signal arrived).
        on_boundary: ``(state)`` after every cycle in which a run ended a target (checkpoints).
        reward_scale_deg: graded reward (``network.reward_scale_deg``): a rewarded move's level
            is min(1, |distance change| / this); None: binary.
        rest_after_hold_steps: a joint whose own hold count (the arm's reach rules on the
            joint's own distance) has reached this many steps, or whose tracker has reached,
            learns no more until its run's next target or phase, even if it leaves its target
            meanwhile (``network.rest_after_hold_steps``; None: never). The joint trackers
            restart wherever the arm's does and are counted either way.
        learns_after: the networks learn again after this loop. False lets a run's networks
            drop their eligibility traces once none of its remaining phases learns (a frozen
            evaluation): the same spikes, weights and rows, less work per spike.
    """
    st = state if state is not None else LoopState.start(arms, dof, targets, phases, metrics)
    sched, tracker, q = st.schedule, st.tracker, st.q
    result = LoopResult(state=st)
    try:
        while not sched.finished.all() and not stop:
            active = ~sched.finished
            kinds = sched.rewards()
            target = st.target_full[:, :dof]
            plastic = active & (kinds != "none")
            if rest_after_hold_steps is not None:  # per joint: a rested joint keeps its weights
                plastic = plastic[:, None] & ~st.rested
            keep = None if learns_after else sched.learns_from_now()
            out = controller.step(active, q[:, :dof], target, st.reward_up, st.reward_down, plastic,
                                  keep_traces=keep)
            cmd = q[active]
            cmd[:, :dof] += out.delta_deg[active]
            q[active] = command_arms([arms[b] for b in np.flatnonzero(active)], cmd)
            dist = dist_deg(q[:, :dof], target)
            if recorder.enabled:
                pathways = _pathway_means(controller, active, dof)
                recorder.add(_step_meta(controller.name, seeds, sched, targets.ids[st.target_ix], active),
                             {"angle_deg": q[active, :dof], "target_deg": target[active],
                              "dist_deg": dist[active], "dopamine": out.dopamine[active],
                              "s_up": out.s_up[active], "s_down": out.s_down[active],
                              "w_mean_up": out.w_mean_up[active], "w_mean_down": out.w_mean_down[active],
                              **{c: pathways[active, :, k] for k, c in enumerate(PATHWAY_COLUMNS)}})
            st.reward_up[:] = st.reward_down[:] = 0.0  # delivered during the next cycle
            for kind in set(kinds[active].tolist()):
                rows = active & (kinds == kind)
                r = compute_reward(kind, st.prev_dist[rows], dist[rows], out.s_up[rows],
                                   out.s_down[rows], graded=reward_scale_deg is not None,
                                   graded_scale_deg=reward_scale_deg or 1.0)
                st.reward_up[rows], st.reward_down[rows] = r.reward_up, r.reward_down
            st.prev_dist[:] = dist
            done = tracker.update(mean_over_joints(dist), sigma_over_joints(dist))
            jt = st.joint_tracker
            jt.update(dist.reshape(-1))
            if rest_after_hold_steps is not None:
                st.rested |= (jt.reached | (jt.hold >= rest_after_hold_steps)).reshape(st.rested.shape)
            over = sched.count_steps(active, done)
            ended = np.flatnonzero(active & (done | over))  # reached or timed out, or cut by its phase
            boundary = ended.size > 0
            for b in ended:
                target_done, phase_over = bool(done[b]), bool(over[b])
                row = target_row(controller.name, int(seeds[b]), sched.phase(b),
                                 int(targets.ids[st.target_ix[b]]), dof, target_done and bool(tracker.reached[b]),
                                 float(tracker.steps_to_reach[b]) if target_done else float("nan"),
                                 q[b], st.target_full[b], arms[b].fk_deg(q[b]),
                                 (targets.pos_m[st.target_ix[b]], targets.quat_xyzw[st.target_ix[b]]))
                recorder.add_target(row)
                result.target_rows.append(row)
                sched.seq[b] += 1
                if phase_over and not st.end_phase(b):
                    continue
                if target_done:
                    st.set_target(b, arms, targets)
                elif phase_over:  # the cut target carries on into the next phase
                    st.restart_trackers(b, sched.phase(b).goal)
                    sched.step_in_target[b] = 0
            st.step += 1
            result.steps += 1
            if on_step is not None:
                on_step(len(result.target_rows), st.step)
            if boundary and on_boundary is not None:
                on_boundary(st)
            if pacer is not None:
                pacer.tick()
        result.interrupted = not sched.finished.all()
    except (KeyboardInterrupt, Interrupted) as exc:
        result.interrupted, result.clean = True, False
        result.signum = getattr(exc, "signum", 2)
    return result


def _pathway_means(controller, active: np.ndarray, dof: int) -> np.ndarray:
    """(B, dof, 4) pathway mean weights of a controller with networks; zeros for one without."""
    read = getattr(controller, "pathway_means", None)
    return read(active) if read is not None else np.zeros((len(active), dof, 4))


def _step_meta(name: str, seeds, sched: Schedule, target_ids: np.ndarray, active: np.ndarray) -> dict:
    """The per-run columns of one cycle's step rows (active runs only)."""
    phase, reward, goal = sched.labels(active)
    return {"controller": np.full(int(active.sum()), name, dtype=object),
            "seed": np.asarray(seeds, dtype=np.int64)[active], "phase": phase, "reward": reward,
            "goal": goal, "target_id": target_ids[active], "step": sched.step_in_target[active].copy(),
            "_seq": sched.seq[active].copy()}


def planned_targets(phases: list[Phase], n_runs: int) -> int | None:
    """Targets the loop will score, if every phase is measured in targets."""
    if any(p.targets is None for p in phases):
        return None
    return n_runs * sum(p.targets for p in phases)

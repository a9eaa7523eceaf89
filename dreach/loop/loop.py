"""The closed loop of paper Fig. 6 as an object that steps: encode, simulate, decode, command the
arm, reward, score.

B independent runs (one arm and seed each) step together, each through its own phases and
targets at its own pace (:class:`~dreach.loop.schedule.Schedule`); a run that has finished waits
without being stepped, so its rows do not depend on its batch-mates. :class:`ReachLoop` does one
cycle per :meth:`ReachLoop.step`; :func:`closed_loop` drives it to the end (progress, checkpoints,
pacing, signals), which is what ``train``, ``evaluate``, ``run``, sweeps and the benchmarks run.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import numpy as np

from .. import checks
from ..arms.ik.targets import TargetSet, as_targets
from ..arms.sim.arm import command_arms, hold_angles, stepped_together
from ..arms.sim.fk import BatchFK
from ..exceptions import DreachError, WeightsError
from ..files.signals import Interrupted
from ..geometry import matrix_to_quat_xyzw
from ..spec import LoopSpec, MetricsSpec, load_spec
from .build import load_targets, load_weight_arrays, load_weights, make_arms, make_networks
from .controllers import IKController, SNNController
from .cycle import after_move
from .metrics import (
    EE_THRESHOLD_COLUMNS,
    dist_deg,
    ee_errors,
    mean_over_joints,
    sigma_over_joints,
)
from .pacing import Pacer
from .perturb import ArmChanges
from .results import ADAPT_COLUMNS, PATHWAY_COLUMNS, StepLog
from .reward import REWARD_CODE, compute_reward
from .schedule import LoopState, Phase, Schedule, eval_phase, train_phases


def target_row(controller: str, seed: int, phase: Phase, target_id: int, dof: int, reached: bool,
               steps_to_reach: float, q_deg: np.ndarray, target_deg: np.ndarray,
               pose: tuple[np.ndarray, np.ndarray], target_pose: tuple[np.ndarray, np.ndarray],
               ee_steps: dict | None = None) -> dict:
    """One targets.csv row: how the target ended and the joint and end-effector errors left;
    ``ee_steps``: the first step from which the EE stayed within each threshold
    (:meth:`dreach.loop.metrics.EEThresholdTracker.columns`; None: NaN)."""
    dist = dist_deg(q_deg[:dof], target_deg[:dof])
    pos_err_mm, rot_err_deg = ee_errors(*pose, *target_pose)
    return {"controller": controller, "seed": seed, "phase": phase.name, "reward": phase.reward,
            "goal": phase.goal, "target_id": target_id, "dof": dof, "reached": int(reached),
            "steps_to_reach": steps_to_reach, "mean_dist_deg": float(mean_over_joints(dist)),
            "sigma_deg": float(sigma_over_joints(dist)), "ee_pos_err_mm": pos_err_mm,
            "ee_rot_err_deg": rot_err_deg,
            **(ee_steps or dict.fromkeys(EE_THRESHOLD_COLUMNS, float("nan")))}


class ReachLoop:
    """B runs of the closed loop, one cycle per :meth:`step`, Gymnasium-style.

    Per cycle: the controller steps the active runs, the arms move (driven joints only; with
    ``robot.still_joints: hold`` a still joint, an undriven one too, is held at its setpoint), the
    recorder gets one row per run and joint, each run's reward for the next cycle is computed
    from its phase's function, the trackers count the step, and the schedule moves each run to
    its next target or phase (a phase cut by its step count scores the target it cuts).

    Args:
        controller: a :class:`~dreach.loop.controllers.Controller`. arms: one Arm per run.
        dof: joints driven (the first ``dof`` of the arm). targets: taken in order (and
            cyclically) across the phases. phases: every run's schedule. metrics: the reach rules.
        seeds: one per run (row labels). recorder: gets step rows and target rows (None: none
            kept). rules: the loop's learning rules (``spec.loop``).
        learns_after: the networks learn again after this loop. False lets a run's networks
            drop their eligibility traces once none of its remaining phases learns (a frozen
            evaluation): the same spikes, weights and rows, less work per spike.
    """

    def __init__(self, controller, arms: list, dof: int, targets: TargetSet, phases: list[Phase],
                 metrics: MetricsSpec, seeds: list[int], recorder: StepLog | None = None,
                 rules: LoopSpec | None = None, learns_after: bool = True) -> None:
        self.controller, self.arms, self.dof, self.targets = controller, arms, dof, targets
        self.phases, self.metrics, self.seeds = phases, metrics, list(seeds)
        self.recorder = recorder if recorder is not None else StepLog(enabled=False)
        self.rules = rules or LoopSpec()
        self.learns_after = learns_after
        self.state: LoopState | None = None
        self._pathways: tuple[bytes, np.ndarray] | None = None
        # one description for every run's arm: the loop's arms are one robot
        self._robot = arms[0].description
        self._lower_deg, self._upper_deg = arms[0].lower_deg, arms[0].upper_deg
        self._fk = BatchFK(self._robot)  # the EE tracker's forward kinematics, all arms at once
        # the changes of the arm per phase; every controller senses and moves through them
        self.changes = ArmChanges(phases, dof)
        self._seeds = np.asarray(self.seeds, dtype=np.int64)
        # targets.csv rows with the adaptation columns: a loop that changes the arm, or one whose
        # rows join a perturbed run's table (its evaluation on the nominal arm)
        self._adapt_rows = self.changes.any or ADAPT_COLUMNS[0] in self.recorder.target_columns
        self._compiled = not self.changes.any and stepped_together(arms)
        self._holds = any(getattr(a, "holds_still_joints", False) for a in arms)
        a0 = arms[0]
        self._stepping = tuple(np.ascontiguousarray(x, dtype=np.float64) for x in (
            a0.lower_deg, a0.upper_deg, a0.joint_step_deg))

    @classmethod
    def from_spec(cls, spec, *, weights=None, split: str = "test", controller: str = "snn",
                  record_steps: bool = False, targets: TargetSet | None = None) -> ReachLoop:
        """A loop built as ``dreach evaluate`` builds its stages: the spec's arms (one per seed),
        its ``split`` targets and, for ``controller="snn"``, its networks holding ``weights`` (a
        ``weights.npz`` path or the ``weights`` of a result; None: untrained). The phases: the
        evaluation phase on ``test`` (learning as ``evaluation.learning``), the spec's schedule
        on ``train``. ``targets``: a :class:`~dreach.arms.ik.targets.TargetSet` of one's own instead
        of the split's (every one of them scored on ``test``). Call :meth:`reset`, then
        :meth:`step` until :attr:`finished`; :meth:`close` frees the arms.
        """
        spec = load_spec(spec)
        checks.choice(split, "split", ("train", "test"))
        checks.choice(controller, "controller", ("snn", "ik"))
        if not isinstance(record_steps, bool):
            raise DreachError(f"record_steps: {checks.shown(record_steps)}; allowed: True or False")
        if weights is not None and not isinstance(weights, (dict, str, os.PathLike)):
            raise WeightsError(f"weights: {checks.shown(weights)}; allowed: a weights.npz path or "
                               "the weights of a result (result.weights)")
        seeds = list(spec.runs.seeds)
        if targets is not None:
            targets = as_targets(targets, spec.robot.n_joints)
        else:
            targets = load_targets(spec, split, spec.evaluation.targets if split == "test" else None)
        arms = make_arms(spec, len(seeds))
        if controller == "snn":
            nets = make_networks(spec, seeds)
            if isinstance(weights, dict):
                load_weight_arrays(nets, weights)
            elif weights is not None:
                load_weights(nets, weights, weights_only=True)
            ctrl = SNNController(nets, log_weights=record_steps)
        else:
            ctrl = IKController(arms[0].max_step_deg)
        phases = [eval_phase(spec, len(targets))] if split == "test" else train_phases(spec)
        return cls(ctrl, arms, spec.robot.dof, targets, phases, spec.metrics, seeds,
                   StepLog(enabled=record_steps), spec.loop)

    def close(self) -> None:
        """Free the arms (and a NEST kernel)."""
        for arm in self.arms:
            arm.close()
        close = getattr(getattr(self.controller, "networks", None), "close", None)
        if close is not None:
            close()

    # ------------------------------------------------------------------ reset
    def reset(self, seed: int | None = None, state: dict | LoopState | None = None
              ) -> tuple[dict, dict]:
        """Arms at their start pose and every run on its first target, or the loop as a
        checkpoint's ``state`` (:meth:`LoopState.state_dict`) left it. ``seed`` is accepted for
        Gymnasium's signature: the runs' random numbers are keyed by their own seeds."""
        # the step rows' pathway means of the last read (weights frozen since: the same numbers)
        self._pathways: tuple[bytes, np.ndarray] | None = None
        if isinstance(state, LoopState):
            self.state = state
        elif state is not None:
            self.state = LoopState.from_state(state, self.arms, self.dof, self.targets, self.phases,
                                              self.metrics)
        else:
            self.state = LoopState.start(self.arms, self.dof, self.targets, self.phases,
                                         self.metrics)
        return self.observation(), {"target_rows": []}

    @property
    def finished(self) -> bool:
        """Whether every run has finished its phases."""
        return bool(self.state.schedule.finished.all())

    def observation(self) -> dict:
        """Every run's joint angles (as its sensors read them: :meth:`sensed`) and target angles
        of the driven joints [deg], (B, dof) each."""
        st = self.state
        return {"angle_deg": self.sensed(), "target_deg": st.target_full[:, :self.dof].copy()}

    def sensed(self, after_step: bool = False) -> np.ndarray:
        """(B, dof) the driven joints' angles [deg] as the sensors read them now (the true angles
        unless a phase changes the arm: :class:`~dreach.loop.perturb.ArmChanges`); ``after_step``:
        the reading of the coming cycle (its noise keyed one cycle on)."""
        st = self.state
        q = st.q[:, :self.dof].copy()
        if not self.changes.any:
            return q
        sched = st.schedule
        return self.changes.sense(q, sched.phase_ix, self._seeds, sched.steps_in_phase + after_step)

    # ------------------------------------------------------------------ step
    def step(self) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray, dict]:
        """One cycle of every active run.

        Returns ``(obs, reward, terminated, truncated, info)``: reward (B,) the mean over joints
        of the dopamine level earned by this move (delivered during the next cycle); terminated
        (B,) a run's target was reached by the reach rules; truncated (B,) it ended otherwise
        (timeout, or a phase that ended mid-target); info: ``target_rows`` (the targets.csv rows
        of the targets that ended), ``active`` (B,) the runs stepped, ``dist_deg`` (B, dof).
        """
        st, dof = self.state, self.dof
        sched = st.schedule
        active = ~sched.finished
        codes = sched.reward_codes()
        target = st.target_full[:, :dof]
        plastic = active & (codes != REWARD_CODE["none"])
        if self.rules.rest_after_hold_steps is not None:  # per joint: a rested joint keeps its weights
            plastic = plastic[:, None] & ~st.rested
        keep = None if self.learns_after else sched.learns_from_now()
        changed = self.changes.any
        seen = self.sensed() if changed else st.q[:, :dof]
        if changed:  # the reward compares what the sensors read before and after the move
            st.prev_dist[:] = dist_deg(seen, target)
        out = self.controller.step(active, seen, target, st.reward_up, st.reward_down, plastic,
                                   keep_traces=keep)
        # the step rows' labels and step numbers as they are before the counters move
        meta = self._step_meta(active) if self.recorder.enabled else None
        if self.compiled:
            dist, done, over, reward = self._after_move_compiled(out, active, codes)
        else:
            dist, done, over = self._after_move(out, active, target)
        if meta is not None:
            self._record(meta, out, active, target, dist, bool(np.any(plastic)))
        reached = active & done & st.tracker.reached
        ended = active & (done | over)  # reached or timed out, or cut by its phase
        rows = [self._end_target(b, bool(done[b]), bool(over[b])) for b in np.flatnonzero(ended)]
        st.step += 1
        if not self.compiled:
            reward = np.where(active, (st.reward_up + st.reward_down).mean(axis=1), 0.0)
        info = {"target_rows": rows, "active": active, "dist_deg": dist}
        return self.observation(), reward, reached, ended & ~reached, info

    @property
    def compiled(self) -> bool:
        """Whether a cycle's work after the controller is one compiled call
        (:func:`dreach.loop.cycle.after_move`): every arm stepped together kinematically
        (headless) and no phase changes the arm. Otherwise the same rules run one by one."""
        return self._compiled

    def _after_move_compiled(self, out, active: np.ndarray, codes: np.ndarray):
        """:func:`~dreach.loop.cycle.after_move` on the loop's arrays; (dist, done, over, reward)."""
        st, n = self.state, len(self.arms)
        dist, done = np.empty((n, self.dof)), np.empty(n, dtype=bool)
        over, reward = np.empty(n, dtype=bool), np.empty(n)
        ee, sched, scale = st.ee_tracker, st.schedule, self.rules.reward_scale_deg
        rest = self.rules.rest_after_hold_steps
        after_move(active, np.ascontiguousarray(out.delta_deg, dtype=np.float64), st.q,
                   st.target_full, *self._stepping, codes, scale is not None, float(scale or 1.0),
                   np.ascontiguousarray(out.s_up), np.ascontiguousarray(out.s_down),
                   st.prev_dist, st.reward_up, st.reward_down, dist, st.tracker.arrays(),
                   st.joint_tracker.arrays(), st.tracker.rules(), st.rested,
                   -1 if rest is None else int(rest), st.target_ix, self.targets.pos_m,
                   self._fk.chain(), ee.thresholds_mm, ee.steps, ee.settled_step, ee.last_err_mm,
                   sched.counters(), done, over, reward)
        hold_angles(self.arms, st.q, np.flatnonzero(active))
        return dist, done, over, reward

    def _after_move(self, out, active: np.ndarray, target: np.ndarray):
        """The arms moved, the rewards, the trackers and the counters, rule by rule (any arm,
        any change of the arm); (dist, done, over)."""
        st, dof, arms = self.state, self.dof, self.arms
        sched, tracker, q = st.schedule, st.tracker, st.q
        changed = self.changes.any
        cmd = q[active]
        move = out.delta_deg[active]
        if changed:
            move = self.changes.actuate(move, sched.phase_ix, st.cmd_hist, active)
        if self._holds:  # each arm holds its still joints (robot.still_joints: hold)
            full = np.zeros_like(cmd)
            full[:, :dof] = move
            q[active] = np.array([arms[b].move(m) for b, m in zip(np.flatnonzero(active), full,
                                                                   strict=True)]).reshape(cmd.shape)
        else:
            cmd[:, :dof] += move
            q[active] = command_arms([arms[b] for b in np.flatnonzero(active)], cmd)
        dist = dist_deg(q[:, :dof], target)  # scored on the true angles
        felt = dist_deg(self.sensed(after_step=True), target) if changed else dist
        self._rewards(sched.rewards(), active, felt, out)
        st.prev_dist[:] = felt
        done = tracker.update(mean_over_joints(dist), sigma_over_joints(dist))
        self._track_ee(active)
        jt = st.joint_tracker
        jt.update(dist.reshape(-1))
        if self.rules.rest_after_hold_steps is not None:
            st.rested |= (jt.reached | (jt.hold >= self.rules.rest_after_hold_steps)).reshape(st.rested.shape)
        over = sched.count_steps(active, done)
        return dist, done, over

    def _step_meta(self, active: np.ndarray) -> dict:
        st = self.state
        return _step_meta(self.controller.name, self.seeds, st.schedule,
                          self.targets.ids[st.target_ix], active)

    def _record(self, meta: dict, out, active: np.ndarray, target: np.ndarray,
                dist: np.ndarray, learned: bool) -> None:
        st, dof = self.state, self.dof
        read = getattr(self.controller, "pathway_means", None)
        if read is None:
            pathways = np.zeros((len(active), dof, 4))
        else:  # read again only after a cycle that could change the weights (or other runs)
            key = active.tobytes()
            if learned or self._pathways is None or self._pathways[0] != key:
                self._pathways = (key, read(active))
            pathways = self._pathways[1]
        self.recorder.add(
            meta,
            {"angle_deg": st.q[active, :dof], "target_deg": target[active], "dist_deg": dist[active],
             "dopamine": out.dopamine[active], "s_up": out.s_up[active], "s_down": out.s_down[active],
             "w_mean_up": out.w_mean_up[active], "w_mean_down": out.w_mean_down[active],
             **{c: pathways[active, :, k] for k, c in enumerate(PATHWAY_COLUMNS)}})

    def _track_ee(self, active: np.ndarray) -> None:
        """Count the step in each active run's EE threshold tracker (its position error now).

        The tool positions come from the robot description's chain, every active run in one
        compiled call (:class:`dreach.arms.sim.fk.BatchFK`; one pybullet query per arm and cycle cost
        more than a 6-joint network's cycle); it agrees with the description's numpy FK to
        ~1e-15 m and with pybullet's to 1e-7 m (tested), far inside the thresholds' resolution."""
        st, targets = self.state, self.targets
        err = np.full(len(active), np.nan)
        rows = np.flatnonzero(active)
        if rows.size and self.changes.links:  # a link changed: each run by its phase's lengths
            for b in rows:
                robot = self.changes.scaled_robot(self._robot, st.schedule.phase_ix[b])
                pos_m = robot.fk_matrix(np.clip(st.q[b], self._lower_deg, self._upper_deg))[:3, 3]
                err[b] = 1000.0 * np.linalg.norm(pos_m - targets.pos_m[st.target_ix[b]])
        elif rows.size:
            err = self._fk.position_errors_mm(st.q, active, targets.pos_m, st.target_ix)
        st.ee_tracker.update(err, live=active)

    def _rewards(self, kinds: np.ndarray, active: np.ndarray, dist: np.ndarray, out) -> None:
        """Each run's dopamine for the next cycle, from its phase's reward function."""
        st, scale = self.state, self.rules.reward_scale_deg
        st.reward_up[:] = st.reward_down[:] = 0.0  # delivered during the next cycle
        for kind in set(kinds[active].tolist()):
            rows = active & (kinds == kind)
            r = compute_reward(kind, st.prev_dist[rows], dist[rows], out.s_up[rows], out.s_down[rows],
                               graded=scale is not None, graded_scale_deg=scale or 1.0)
            st.reward_up[rows], st.reward_down[rows] = r.reward_up, r.reward_down

    def target_row_now(self, b: int, target_done: bool = False) -> dict:
        """Run ``b``'s targets.csv row of its target as it stands (``target_done``: the tracker
        ended it, reached or not; else cut short: not reached, no steps to reach); the loop is
        left as it is."""
        st, tracker, targets = self.state, self.state.tracker, self.targets
        tix = st.target_ix[b]
        row = target_row(self.controller.name, int(self.seeds[b]), st.schedule.phase(b),
                         int(targets.ids[tix]), self.dof, target_done and bool(tracker.reached[b]),
                         float(tracker.steps_to_reach[b]) if target_done else float("nan"),
                         st.q[b], st.target_full[b], self._tool_pose(b),
                         (targets.pos_m[tix], targets.quat_xyzw[tix]), st.ee_tracker.columns(b))
        if targets.position_only:  # the orientation was free: its error measures nothing
            row["ee_rot_err_deg"] = float("nan")
        if self._adapt_rows:
            row.update(self._adapt_fields(b))
        return row

    def _end_target(self, b: int, target_done: bool, phase_over: bool) -> dict:
        """Score run ``b``'s target, then move it on (next target, next phase, or finished)."""
        st, sched, targets = self.state, self.state.schedule, self.targets
        row = self.target_row_now(b, target_done)
        self.recorder.add_target(row)
        sched.seq[b] += 1
        before = int(sched.phase_ix[b])
        if phase_over and not st.end_phase(b):
            return row
        if phase_over and not self.changes.same_delay(before, int(sched.phase_ix[b])):
            st.cmd_hist[b] = 0.0  # the delay changes: the commands in flight are dropped
        if target_done:
            st.set_target(b, self.arms, targets)
        elif phase_over:  # the cut target carries on into the next phase
            st.restart_trackers(b, sched.phase(b).goal)
            sched.step_in_target[b] = 0
        return row


    def _tool_pose(self, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Run ``b``'s tool pose (position [m], quaternion xyzw) by its arm's numpy FK, or by its
        phase's link lengths where a link changed."""
        q = self.state.q[b]
        if not self.changes.links:
            return self.arms[b].numpy_fk_deg(q)
        robot = self.changes.scaled_robot(self._robot, self.state.schedule.phase_ix[b])
        m = robot.fk_matrix(np.clip(q, self._lower_deg, self._upper_deg))
        return m[:3, 3].copy(), matrix_to_quat_xyzw(m[:3, :3])

    def _adapt_fields(self, b: int) -> dict:
        """The targets.csv fields of a run whose schedule changes the arm: the changes in force
        (:data:`~dreach.loop.results.ADAPT_COLUMNS`), the target's cycles, each joint's final distance."""
        st = self.state
        kind, joints, value = self.changes.labels[min(int(st.schedule.phase_ix[b]),
                                                      len(self.phases) - 1)]
        dist = dist_deg(st.q[b, :self.dof], st.target_full[b, :self.dof])
        return {"perturb_kind": kind, "perturb_joints": joints, "perturb_value": value,
                "target_cycles": int(st.tracker.steps[b]),
                "joint_dist_deg": " ".join(f"{d:.3f}" for d in dist)}


def _step_meta(name: str, seeds, sched: Schedule, target_ids: np.ndarray, active: np.ndarray) -> dict:
    """The per-run columns of one cycle's step rows (active runs only)."""
    phase, reward, goal = sched.labels(active)
    return {"controller": np.full(int(active.sum()), name, dtype=object),
            "seed": np.asarray(seeds, dtype=np.int64)[active], "phase": phase, "reward": reward,
            "goal": goal, "target_id": target_ids[active], "step": sched.step_in_target[active].copy(),
            "_seq": sched.seq[active].copy()}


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


def closed_loop(loop: ReachLoop, *, on_step=None, pacer: Pacer | None = None, stop=None,
                on_boundary=None) -> LoopResult:
    """Step ``loop`` (reset or restored) until every run has finished or ``stop`` is truthy.

    on_step: ``(n_done, step)`` after every cycle (progress). pacer: holds cycles to the clock.
    on_boundary: ``(state)`` after every cycle in which a run ended a target (checkpoints).
    """
    if not isinstance(loop, ReachLoop):
        raise DreachError(f"loop: {checks.shown(loop)}; allowed: a ReachLoop (ReachLoop.from_spec)")
    if loop.state is None:
        raise DreachError("loop: not reset; call loop.reset() first")
    for name, fn in (("on_step", on_step), ("on_boundary", on_boundary)):
        if fn is not None and not callable(fn):
            raise DreachError(f"{name}: {checks.shown(fn)}; allowed: a function, or None")
    result = LoopResult(state=loop.state)
    try:
        while not loop.finished and not stop:
            rows = loop.step()[4]["target_rows"]
            result.target_rows += rows
            result.steps += 1
            if on_step is not None:
                on_step(len(result.target_rows), loop.state.step)
            if rows and on_boundary is not None:
                on_boundary(loop.state)
            if pacer is not None:
                pacer.tick()
        result.interrupted = not loop.finished
    except (KeyboardInterrupt, Interrupted) as exc:
        result.interrupted, result.clean = True, False
        result.signum = getattr(exc, "signum", 2)
    return result

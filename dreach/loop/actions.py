"""The core of ``dreach/Reach-v0`` (:mod:`dreach.envs`) and of the RL agents' training envs
(:mod:`dreach.agents.rl`): one :class:`ReachLoop` of ``n`` runs driven by outside actions.

An action is each driven joint's Δθ for one cycle as a share of the arm's speed limit per cycle,
in [-1, 1]; the observation is the driven joints' angles, then their target angles, in degrees
divided by 180; the reward is the paper's towards reward (the share of driven joints whose
distance shrank) or ``dense`` (−mean distance / 180). The envs add only Gymnasium's interface.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .. import checks
from ..arms.ik.targets import TargetSet, as_targets
from ..arms.sim.fk import BatchFK
from ..exceptions import DreachError, EnvError
from ..files.cache import robot_key
from ..files.io import excerpt
from ..geometry import rotation_errors_deg
from ..spec import CHAIN_MAX_DOF, ExperimentSpec, load_spec
from .build import load_targets, make_arms
from .controllers import ActionController
from .loop import ReachLoop
from .metrics import mean_over_joints, sigma_over_joints
from .schedule import Phase

REWARDS = ("towards", "dense")


def _spec_of(spec) -> ExperimentSpec:
    return spec if isinstance(spec, ExperimentSpec) else load_spec(spec)


def real_action(action) -> np.ndarray:
    """``action`` as a float64 array, or EnvError if it is not real numbers (a string, a dict, a
    complex or boolean array, anything numpy cannot make numbers of): the imaginary part of a
    complex action was once dropped silently."""
    if isinstance(action, (str, bytes, dict)):
        raise EnvError(f"action: a {type(action).__name__}; allowed: real numbers in [-1, 1] per joint")
    try:
        a = np.asarray(action)
    except (TypeError, ValueError) as exc:
        why = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise EnvError(f"action: not an array of numbers ({excerpt(why, 80)}); allowed: real "
                       "numbers in [-1, 1] per joint") from None
    if a.dtype.kind not in "iuf":
        raise EnvError(f"action: {a.dtype} values; allowed: real numbers in [-1, 1] per joint")
    return a.astype(np.float64)


class ReachCore:
    """What the Gymnasium envs and the RL agents' training envs share: the spec, the arms, the
    targets and one ReachLoop of ``n`` runs driven by outside actions (a share of the speed limit
    per joint and cycle), with the observation, the reward and the info of ``dreach/Reach-v0``."""

    def __init__(self, spec, n: int, split: str, reward: str, robot: str | None, dof: int | None,
                 targets: TargetSet | None) -> None:
        spec = _spec_of(spec if spec is not None else {})
        if robot is not None or dof is not None:
            spec = _with_robot(spec, robot, dof)
        if targets is not None:
            targets = as_targets(targets, spec.robot.n_joints)
        checks.choice(reward, "reward", REWARDS)
        checks.choice(split, "split", ("train", "test"))
        self.spec, self.n, self.reward_kind = spec, int(n), reward
        self.dof = spec.robot.dof
        self.targets = targets if targets is not None else load_targets(
            spec, split, make_datasets=True)
        self.arms = make_arms(spec.model_copy(update={"robot": spec.robot.model_copy(
            update={"gui": False})}), self.n)
        a0 = self.arms[0]
        self._fk = BatchFK(a0.description)  # the tool poses of the infos, every arm in one call
        self.max_step_deg = np.asarray(a0.joint_step_deg, dtype=np.float64)[:self.dof]
        lo, hi = a0.lower_deg[:self.dof] / 180.0, a0.upper_deg[:self.dof] / 180.0
        self.observation_space = spaces.Box(np.concatenate([lo, lo]), np.concatenate([hi, hi]),
                                            dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (self.dof,), dtype=np.float64)
        self.controller = ActionController(self.n, self.dof)
        phases = [Phase("episode", "none", "towards", targets=1)]
        self.loop = ReachLoop(self.controller, self.arms, self.dof, self.targets, phases,
                              spec.metrics, list(range(self.n)))
        self.loop.reset()

    def obs(self) -> np.ndarray:
        st = self.loop.state
        lo, hi = self.observation_space.low, self.observation_space.high
        # the joint angles as the loop's sensors read them (the true ones unless a phase changes
        # the arm), so an agent meets the same arm as every other controller
        raw = np.concatenate([self.loop.sensed(), st.target_full[:, :self.dof]], axis=1) / 180.0
        return np.clip(raw, lo, hi)

    def start(self, b: int, target_ix: int, keep_pose: bool) -> None:
        self.loop.state.restart_run(b, self.arms, self.targets, target_ix, keep_pose)

    def deltas(self, action) -> np.ndarray:
        a = real_action(action)
        want = (self.n, self.dof)
        if a.shape != want and not (self.n == 1 and a.shape == (self.dof,)):
            raise EnvError(f"action: shape {a.shape}; allowed: {want[1:] if self.n == 1 else want}")
        if not np.all(np.isfinite(a)):
            raise EnvError("action: holds NaN or inf; allowed: finite numbers in [-1, 1]")
        if np.any(np.abs(a) > 1.0 + 1e-9):
            raise EnvError("action: outside the action space; allowed: [-1, 1] per joint (a "
                              "share of the speed limit per cycle)")
        return np.clip(a.reshape(want), -1.0, 1.0) * self.max_step_deg

    def advance(self, action, with_info: bool = True
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list]:
        """One cycle of every run; (obs, reward, terminated, truncated, per-run infos; without
        ``with_info`` only the ended runs' ``target_row``)."""
        st = self.loop.state
        prev = np.abs(st.q[:, :self.dof] - st.target_full[:, :self.dof])
        self.controller.set_action(self.deltas(action))
        target_ix = st.target_ix.copy()
        _, _, terminated, truncated, info = self.loop.step()
        dist = info["dist_deg"]
        if self.reward_kind == "towards":
            reward = (dist < prev - 1e-9).mean(axis=1)
        else:
            reward = -mean_over_joints(dist) / 180.0
        rows = {r["seed"]: r for r in info["target_rows"]}
        if not with_info:
            return self.obs(), reward, terminated, truncated, [rows.get(b) for b in range(self.n)]
        infos = [self.info(b, dist[b], int(target_ix[b]), rows.get(b)) for b in range(self.n)]
        return self.obs(), reward, terminated, truncated, infos

    def infos(self, target_ix: np.ndarray, rows: list) -> dict:
        """Every run's info (:meth:`info`'s keys but the angles) as arrays of ``n``, the tool
        pose errors of all runs in one FK pass; ``target_row`` (object, None for runs whose
        episode goes on) with its mask ``_target_row``."""
        st, dof = self.loop.state, self.dof
        dist = np.abs(st.q[:, :dof] - st.target_full[:, :dof])
        rot, pos = self._fk.poses(st.q)
        pos_err_mm = 1000.0 * np.linalg.norm(pos - self.targets.pos_m[target_ix], axis=1)
        rot_err_deg = rotation_errors_deg(rot, self.targets.quat_xyzw[target_ix])
        steps = st.schedule.step_in_target.astype(np.int64).copy()
        for b, row in enumerate(rows):
            if row is not None:
                steps[b] = int(row["steps_to_reach"]) if row["reached"] else int(self.spec.metrics.timeout_steps)
        ended = np.array([row is not None for row in rows])
        target_row = np.empty(self.n, dtype=object)
        target_row[:] = rows
        return {"mean_dist_deg": mean_over_joints(dist), "sigma_deg": sigma_over_joints(dist),
                "hold": st.tracker.hold.astype(np.int64).copy(), "steps": steps,
                "ee_pos_err_mm": pos_err_mm, "ee_rot_err_deg": rot_err_deg,
                "target_id": self.targets.ids[target_ix].copy(),
                "target_row": target_row, "_target_row": ended}

    def info(self, b: int, dist: np.ndarray | None = None, target_ix: int | None = None,
             row: dict | None = None) -> dict:
        st = self.loop.state
        tix = int(st.target_ix[b] if target_ix is None else target_ix)
        dist = np.abs(st.q[b, :self.dof] - st.target_full[b, :self.dof]) if dist is None else dist
        rot, pos = self._fk.poses(st.q[b:b + 1])
        pos_err_mm = 1000.0 * np.linalg.norm(pos[0] - self.targets.pos_m[tix])
        rot_err_deg = rotation_errors_deg(rot, self.targets.quat_xyzw[tix:tix + 1])[0]
        if row is None:  # mid-episode: the cycles on this target so far
            steps = int(st.schedule.step_in_target[b])
        else:  # the episode ended: its steps to reach, as in targets.csv
            steps = int(row["steps_to_reach"]) if row["reached"] else int(self.spec.metrics.timeout_steps)
        out = {"mean_dist_deg": float(mean_over_joints(dist)),
               "sigma_deg": float(sigma_over_joints(dist)), "hold": int(st.tracker.hold[b]),
               "steps": steps,
               "ee_pos_err_mm": float(pos_err_mm), "ee_rot_err_deg": float(rot_err_deg),
               "target_id": int(self.targets.ids[tix]),
               # the observation's angles before scaling (what a policy in degrees reads exactly)
               "angle_deg": st.q[b, :self.dof].copy(), "target_deg": st.target_full[b, :self.dof].copy()}
        if row is not None:
            out["target_row"] = row
        return out

    def close(self) -> None:
        for arm in self.arms:
            arm.close()


def _with_robot(spec: ExperimentSpec, robot: str | None, dof: int | None) -> ExperimentSpec:
    """The spec with another robot (``ur5``, a built-in name, ``chain`` with ``dof`` or
    ``chainN``; its default datasets, as a spec without ``dataset:`` has) or DoF."""
    if robot is not None and not isinstance(robot, str):
        raise DreachError(f"robot: got {type(robot).__name__}; allowed: ur5, a built-in name "
                          "(dreach robots), chain (with dof) or chainN")
    if dof is not None:
        checks.integer(dof, "dof", 1, CHAIN_MAX_DOF)
    data = spec.model_dump(mode="json")
    if robot is not None:
        if robot == "chain":
            if dof is None:
                raise DreachError("dof: required with robot='chain' (its number of joints); or "
                                  "give robot='chainN'")
            section = {"kind": "chain", "dof": int(dof)}
        elif robot.startswith("chain") and robot[5:].isdigit():
            section = {"kind": "chain", "dof": int(robot[5:])}
        elif robot == "ur5":
            section = {"kind": "ur5"}
        else:
            section = {"kind": "urdf", "name": robot}
        if robot_key(section) != robot_key(data["robot"]):
            data.pop("dataset", None)  # the robot's own default datasets
        data["robot"] = section
    if dof is not None:
        data["robot"]["dof"] = int(dof)
    return load_spec(data)

"""Gymnasium environments over the closed loop: ``dreach/Reach-v0`` and its batched vector form.

One episode is one target, scored by the spec's reach rules (paper section IV-B): it terminates
when the target is reached (held ``metrics.hold_steps`` cycles) and is truncated at
``metrics.timeout_steps``. One step is one 150 ms control cycle (``network.step_ms``).

- Observation: ``Box`` of shape (2·dof,), float64: the driven joints' angles, then their target
  angles, each in degrees divided by 180 (so a UR5 joint's ±360° range is ±2).
  :func:`split_observation` turns it back into degrees.
- Action: ``Box(-1, 1, (dof,))``: each joint's Δθ for this cycle as a share of the arm's speed
  limit per cycle (``robot.max_speed_deg_s · step_ms``); Δθ [deg] = action · that limit.
- Reward, ``reward="towards"`` (default): the paper's towards reward, the share of the driven
  joints whose distance to the target shrank in this cycle (in [0, 1]); ``reward="dense"``:
  −(mean joint distance [deg]) / 180.
- ``info``: ``mean_dist_deg`` and ``sigma_deg`` (paper eqs. 4, 5), ``hold`` (cycles at target
  counted by the reach rules), ``steps``, ``ee_pos_err_mm`` and ``ee_rot_err_deg`` (the tool's
  pose error now, by the robot description's numpy FK; the ``target_row``'s are pybullet's),
  ``target_id``, ``angle_deg`` and ``target_deg`` (the observation in degrees, unrounded); when
  an episode ends also ``target_row`` (its targets.csv row) and ``steps`` is the steps to reach
  (or the timeout).
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from .api import load_spec
from .arms.describe import describe
from .arms.ik.targets import TargetSet
from .arms.sim.scene import Camera, Scene
from .exceptions import DreachError, EnvError
from .files.io import excerpt
from .geometry import matrix_to_quat_xyzw
from .loop import ActionController, Phase, ReachLoop
from .loop.build import load_targets, make_arms
from .loop.metrics import ee_errors, mean_over_joints, sigma_over_joints
from .spec import ExperimentSpec

ENV_ID = "dreach/Reach-v0"
REWARDS = ("towards", "dense")


def split_observation(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angle_deg, target_deg) of an observation (or of a batch of them, last axis)."""
    obs = np.asarray(obs, dtype=np.float64)
    dof = obs.shape[-1] // 2
    return 180.0 * obs[..., :dof], 180.0 * obs[..., dof:]


def _spec_of(spec) -> ExperimentSpec:
    return spec if isinstance(spec, ExperimentSpec) else load_spec(spec)


MAX_NUM_ENVS = 4096  # arms in one vector env (what `dreach bench-env --n` allows)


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


def check_options(options, n_targets: int) -> dict:
    """The reset options as documented (``target_index``: an integer row of the split or None,
    ``keep_pose``: a bool), or EnvError naming the key: ``keep_pose: "no"`` once kept the pose."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise EnvError(f"options: a {type(options).__name__}; allowed: a dict with target_index, keep_pose")
    unknown = set(options) - {"target_index", "keep_pose"}
    if unknown:
        raise EnvError(f"options: unknown key(s) {sorted(map(str, unknown))}; allowed: target_index, "
                       "keep_pose")
    ix = options.get("target_index")
    if ix is not None and (isinstance(ix, (bool, np.bool_)) or not isinstance(ix, (int, np.integer))
                           or not 0 <= ix < n_targets):
        raise EnvError(f"options.target_index: {excerpt(ix)}; allowed: an integer in 0-{n_targets - 1}")
    keep = options.get("keep_pose", False)
    if not isinstance(keep, (bool, np.bool_)):
        raise EnvError(f"options.keep_pose: {excerpt(keep)}; allowed: true or false (a bool)")
    return {"target_index": None if ix is None else int(ix), "keep_pose": bool(keep)}


class _ReachCore:
    """What the single and the vector env share: the spec, the arms, the targets and one
    ReachLoop of ``n`` runs driven by outside actions."""

    def __init__(self, spec, n: int, split: str, reward: str, robot: str | None, dof: int | None,
                 targets: TargetSet | None) -> None:
        spec = _spec_of(spec if spec is not None else {})
        if robot is not None or dof is not None:
            spec = _with_robot(spec, robot, dof)
        if reward not in REWARDS:
            raise DreachError(f"reward: {reward!r}; allowed: {', '.join(REWARDS)}")
        if split not in ("train", "test"):
            raise DreachError(f"split: {split!r}; allowed: train, test")
        self.spec, self.n, self.reward_kind = spec, int(n), reward
        self.dof = spec.robot.dof
        self.targets = targets if targets is not None else load_targets(
            spec, split, make_datasets=True)
        self.arms = make_arms(spec.model_copy(update={"robot": spec.robot.model_copy(
            update={"gui": False})}), self.n)
        a0 = self.arms[0]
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
        raw = np.concatenate([st.q[:, :self.dof], st.target_full[:, :self.dof]], axis=1) / 180.0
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

    def info(self, b: int, dist: np.ndarray | None = None, target_ix: int | None = None,
             row: dict | None = None) -> dict:
        st = self.loop.state
        tix = int(st.target_ix[b] if target_ix is None else target_ix)
        dist = np.abs(st.q[b, :self.dof] - st.target_full[b, :self.dof]) if dist is None else dist
        arm = self.arms[b]
        tool = arm.description.fk_matrix(np.clip(st.q[b], arm.lower_deg, arm.upper_deg))
        pos_err_mm, rot_err_deg = ee_errors(tool[:3, 3], matrix_to_quat_xyzw(tool[:3, :3]),
                                            self.targets.pos_m[tix], self.targets.quat_xyzw[tix])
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
    """The spec with another built-in robot (and its committed datasets, if any) or DoF."""
    data = spec.model_dump(mode="json")
    if robot is not None:
        data["robot"] = {"kind": "ur5"} if robot == "ur5" else (
            {"kind": "chain", "dof": int(robot.removeprefix("chain"))} if robot.startswith("chain")
            else {"kind": "urdf", "name": robot})
        if robot != "ur5":
            data.pop("dataset", None)
            data["dataset"] = _default_datasets(robot)
    if dof is not None:
        data["robot"]["dof"] = int(dof)
    return load_spec(data)


def _default_datasets(robot: str) -> dict:
    """The committed datasets of a built-in robot when there are any, else paths under the temp
    dir that ``make_datasets`` fills (generated once, the same for the same robot; the folder is
    made by the dataset writer, not here)."""
    root = Path(__file__).resolve().parent.parent / "data"
    out = {}
    for split, seed in (("train", 1), ("test", 2)):
        path = root / f"{robot}_{split}.csv"
        if not path.exists():
            path = Path(tempfile.gettempdir()) / "dreach-env-datasets" / f"{robot}_{split}.csv"
        out[split] = {"n": 100, "seed": seed, "path": str(path)}
    return out


class ReachEnv(gym.Env):
    """``dreach/Reach-v0``: one arm reaching one target per episode (see the module docstring).

    Args:
        spec: an ExperimentSpec, a path, a dict or YAML text (default: the built-in defaults,
            UR5 with 6 DoF and the committed datasets). robot / dof: override the spec's arm
            (``ur5``, a built-in name such as ``panda``, or ``chainN`` for an N-joint chain).
        split: which dataset split the targets come from. reward: ``towards`` or ``dense``.
        render_mode: None or ``rgb_array``.

    ``reset(options=...)``: ``target_index`` (a row of the split; default a uniform draw from
    the env's ``np_random``), ``keep_pose`` (start from where the last episode ended, as a run's
    consecutive targets do; default False: the arm's start pose).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 1000.0 / 150.0}

    def __init__(self, spec=None, *, robot: str | None = None, dof: int | None = None,
                 split: str = "train", reward: str = "towards", render_mode: str | None = None,
                 targets: TargetSet | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise DreachError(f"render_mode: {render_mode!r}; allowed: None, rgb_array")
        self.core = _ReachCore(spec, 1, split, reward, robot, dof, targets)
        self.observation_space, self.action_space = self.core.observation_space, self.core.action_space
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1000.0 / self.core.spec.network.step_ms}
        self._needs_reset = True
        self._scene = None

    @property
    def max_step_deg(self) -> np.ndarray:
        """(dof,) the speed limit per cycle [deg]: the Δθ of action 1."""
        return self.core.max_step_deg

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        n = len(self.core.targets)
        opts = check_options(options, n)
        ix = opts.get("target_index")
        if ix is None:
            ix = int(self.np_random.integers(n))
        self.core.start(0, int(ix), opts.get("keep_pose", False))
        self._needs_reset = False
        return self.core.obs()[0], self.core.info(0)

    def step(self, action):
        if self._needs_reset:
            raise DreachError("step: the episode has ended (or never started); call reset() first")
        obs, reward, terminated, truncated, infos = self.core.advance(action)
        self._needs_reset = bool(terminated[0] or truncated[0])
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), infos[0]

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._scene is None:
            robot = describe(self.core.spec.robot)
            self._scene = Scene(robot, marker_radius_m=0.03)
            reach = float(np.linalg.norm(self.core.targets.pos_m, axis=1).max())
            self._camera = Camera.framing([0.0, 0.0, 0.1 * reach], 1.1 * reach, 320, 240)
        st, tix = self.core.loop.state, int(self.core.loop.state.target_ix[0])
        self._scene.set_angles_deg(st.q[0])
        self._scene.set_target(self.core.targets.pos_m[tix], self.core.targets.quat_xyzw[tix])
        rgb, _ = self._scene.render(self._camera)
        return np.asarray(rgb, dtype=np.uint8)

    def close(self):
        if self._scene is not None:
            self._scene.close()
            self._scene = None
        self.core.close()


class ReachVectorEnv(VectorEnv):
    """``num_envs`` arms of ``dreach/Reach-v0`` stepped in one numpy pass (one ReachLoop of that
    many runs). Autoreset is next-step: after a sub-env's episode ends, its next ``step`` starts
    a new episode (its action ignored, reward 0)."""

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, spec=None, *, robot: str | None = None,
                 dof: int | None = None, split: str = "train", reward: str = "towards") -> None:
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) \
                or not 1 <= num_envs <= MAX_NUM_ENVS:
            raise EnvError(f"num_envs: {excerpt(num_envs)}; allowed: an integer in 1-{MAX_NUM_ENVS}")
        num_envs = int(num_envs)
        self.core = _ReachCore(spec, num_envs, split, reward, robot, dof, None)
        self.num_envs = num_envs
        self.single_observation_space = self.core.observation_space
        self.single_action_space = self.core.action_space
        self.observation_space = spaces.Box(np.tile(self.core.observation_space.low, (num_envs, 1)),
                                            np.tile(self.core.observation_space.high, (num_envs, 1)),
                                            dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (num_envs, self.core.dof), dtype=np.float64)
        self._ended = np.zeros(num_envs, dtype=bool)
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if options:  # none are documented for the vector env: never silently ignored
            raise EnvError(f"options: {excerpt(options)}; ReachVectorEnv.reset takes none (each arm "
                           "draws its targets from the seed)")
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        for b in range(self.num_envs):
            self.core.start(b, int(self._rng.integers(len(self.core.targets))), False)
        self._ended[:] = False
        return self.core.obs(), {}

    def step(self, actions):
        actions = real_action(actions).copy()
        ended = np.flatnonzero(self._ended)
        for b in ended:  # next-step autoreset
            self.core.start(int(b), int(self._rng.integers(len(self.core.targets))), False)
        actions[ended] = 0.0
        obs, reward, terminated, truncated, _ = self.core.advance(actions, with_info=False)
        reward[ended] = 0.0
        terminated[ended] = truncated[ended] = False
        self._ended = terminated | truncated
        return obs, reward, terminated, truncated, {}

    def close_extras(self, **kwargs):
        self.core.close()


def register() -> None:
    """Register ``dreach/Reach-v0`` with Gymnasium (done on ``import dreach``)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="dreach.envs:ReachEnv",
                     vector_entry_point="dreach.envs:ReachVectorEnv")


register()

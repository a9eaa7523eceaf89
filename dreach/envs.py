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

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv

from . import checks
from .arms.ik.targets import TargetSet
from .arms.sim.scene import Camera, Scene
from .exceptions import DreachError, EnvError
from .files.io import excerpt
from .loop.actions import ReachCore, real_action
from .urdf.describe import describe

ENV_ID = "dreach/Reach-v0"


def split_observation(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(angle_deg, target_deg) of an observation (or of a batch of them, last axis)."""
    obs = np.asarray(obs, dtype=np.float64)
    dof = obs.shape[-1] // 2
    return 180.0 * obs[..., :dof], 180.0 * obs[..., dof:]


MAX_NUM_ENVS = 4096  # arms in one vector env (what `dreach bench-env --n` allows)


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


class ReachEnv(gym.Env):
    """``dreach/Reach-v0``: one arm reaching one target per episode (see the module docstring).

    Args:
        spec: an ExperimentSpec, a path, a dict or YAML text (default: the built-in defaults,
            UR5 with 6 DoF and the committed datasets). robot / dof: override the spec's arm
            (``ur5``, a built-in name such as ``panda``, ``chain`` with ``dof`` or ``chainN``
            for an N-joint chain; its default datasets, as a spec without ``dataset:``).
        targets: a :class:`~dreach.TargetSet` of one's own instead of the split's.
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
        checks.choice(render_mode, "render_mode", (None, "rgb_array"))
        self.core = ReachCore(spec, 1, split, reward, robot, dof, targets)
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
    """``num_envs`` arms of ``dreach/Reach-v0`` stepped together (one ReachLoop of that many
    runs, its cycle compiled calls over all of them). Autoreset is next-step: after a sub-env's
    episode ends, its next ``step`` starts a new episode (its action ignored, reward 0).

    Arguments as :class:`ReachEnv`'s (``targets``: a :class:`~dreach.TargetSet` of one's own).
    ``reset(options=...)``: ``target_index`` (one row for every arm, or one per arm; default a
    uniform draw per arm; autoresets draw), ``keep_pose``. ``info``: :class:`ReachEnv`'s keys as
    arrays of ``num_envs`` (``ee_pos_err_mm``, ``mean_dist_deg``, ...; not the angles, which are
    the observation), ``target_row`` where ``_target_row`` is True (the episodes that ended).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int, spec=None, *, robot: str | None = None,
                 dof: int | None = None, split: str = "train", reward: str = "towards",
                 targets: TargetSet | None = None) -> None:
        num_envs = checks.integer(num_envs, "num_envs", 1, MAX_NUM_ENVS, EnvError)
        self.core = ReachCore(spec, num_envs, split, reward, robot, dof, targets)
        self.num_envs = num_envs
        self.single_observation_space = self.core.observation_space
        self.single_action_space = self.core.action_space
        self.observation_space = spaces.Box(np.tile(self.core.observation_space.low, (num_envs, 1)),
                                            np.tile(self.core.observation_space.high, (num_envs, 1)),
                                            dtype=np.float64)
        self.action_space = spaces.Box(-1.0, 1.0, (num_envs, self.core.dof), dtype=np.float64)
        self._ended = np.zeros(num_envs, dtype=bool)
        self._rng = np.random.default_rng()

    @property
    def max_step_deg(self) -> np.ndarray:
        """(dof,) the speed limit per cycle [deg]: the Δθ of action 1 (every arm's)."""
        return self.core.max_step_deg

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        if options is not None and not isinstance(options, dict):
            raise EnvError(f"options: a {type(options).__name__}; allowed: a dict with target_index, "
                           "keep_pose")
        rest = dict(options or {})
        ix = self._target_rows(rest.pop("target_index", None))
        keep = check_options(rest, len(self.core.targets)).get("keep_pose", False)
        for b in range(self.num_envs):
            self.core.start(b, int(ix[b]), keep)
        self._ended[:] = False
        st = self.core.loop.state
        return self.core.obs(), self.core.infos(st.target_ix.copy(), [None] * self.num_envs)

    def _target_rows(self, ix) -> np.ndarray:
        n, b = len(self.core.targets), self.num_envs
        if ix is None:
            return self._rng.integers(n, size=b)
        arr = np.asarray(ix)
        if arr.ndim == 0:
            arr = np.full(b, ix)
        ok = arr.shape == (b,) and arr.dtype.kind in "iu" and np.all((arr >= 0) & (arr < n))
        if not ok or isinstance(ix, bool):
            raise EnvError(f"options.target_index: {checks.shown(ix)}; allowed: an integer in "
                           f"0-{n - 1}, or {b} of them (one per arm)")
        return arr.astype(np.int64)

    def step(self, actions):
        actions = real_action(actions).copy()
        ended = np.flatnonzero(self._ended)
        for b in ended:  # next-step autoreset
            self.core.start(int(b), int(self._rng.integers(len(self.core.targets))), False)
        if actions.shape == (self.num_envs, self.core.dof):
            actions[ended] = 0.0
        target_ix = self.core.loop.state.target_ix.copy()
        obs, reward, terminated, truncated, rows = self.core.advance(actions, with_info=False)
        reward[ended] = 0.0
        terminated[ended] = truncated[ended] = False
        self._ended = terminated | truncated
        return obs, reward, terminated, truncated, self.core.infos(target_ix, rows)

    def close_extras(self, **kwargs):
        self.core.close()


def register() -> None:
    """Register ``dreach/Reach-v0`` with Gymnasium (done on ``import dreach``)."""
    if ENV_ID not in gym.registry:
        gym.register(id=ENV_ID, entry_point="dreach.envs:ReachEnv",
                     vector_entry_point="dreach.envs:ReachVectorEnv")


register()

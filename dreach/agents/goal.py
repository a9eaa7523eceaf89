"""The goal-conditioned view of ``dreach/Reach-v0`` that hindsight experience replay (HER) learns
on, for the whole arm or for one joint at a time (the per-joint ``_joint`` kinds).

- Observation: a ``Dict`` of ``observation`` (the driven joints' angles / 180), ``achieved_goal``
  (the same angles / 180: where the arm is) and ``desired_goal`` (the target angles / 180). A
  per-joint view holds one joint's angle and target: the shared policy sees only that joint, as
  each of the network's sub-controllers does.
- Reward, :func:`goal_reward` (vectorised, so HER can recompute it for a relabelled goal):
  ``sparse`` −1 unless the mean joint distance is under ``metrics.reach_deg`` (then 0), ``dense``
  −mean distance / 180.
- Episodes: ``controller.episode_steps`` cycles (default 50), never ended by success (the policy
  learns to stay in the ball, which the scoring's hold needs); the next episode's target (and, per
  joint, its joint) is drawn uniformly and the arm starts where it is. ``info["is_success"]``:
  the mean distance is under ``reach_deg`` now (no hold).

The agents are scored afterwards by the full reach rules (the hold, the timeout) through
:class:`~dreach.agents.rl.AgentController`, from the same loop and row builder as every other
controller.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from ..loop.actions import ReachCore
from ..spec import JOINT_KINDS, ExperimentSpec
from .vec import CoreVecEnvMethods

GOAL_KEYS = ("observation", "achieved_goal", "desired_goal")


def goal_reward(achieved: np.ndarray, desired: np.ndarray, reach_deg: float, kind: str) -> np.ndarray:
    """The reward of being at ``achieved`` when the goal is ``desired`` (both angles / 180, last
    axis the joints, any leading batch shape): ``sparse`` −1.0 unless the mean joint distance is
    < ``reach_deg`` (0.0), ``dense`` −mean distance [deg] / 180."""
    dist_deg = 180.0 * np.abs(np.asarray(achieved, dtype=np.float64)
                              - np.asarray(desired, dtype=np.float64)).mean(axis=-1)
    if kind == "sparse":
        return -(dist_deg >= reach_deg).astype(np.float64)
    return -dist_deg / 180.0


def goal_spaces(lower_deg: np.ndarray, upper_deg: np.ndarray, per_joint: bool):
    """(observation space, action space) of the goal view for joints with these limits [deg] (a
    per-joint view: one joint, bounds spanning every joint's)."""
    lo, hi = np.asarray(lower_deg, dtype=np.float64) / 180.0, np.asarray(upper_deg, dtype=np.float64) / 180.0
    if per_joint:
        lo, hi = np.array([lo.min()]), np.array([hi.max()])
    box = spaces.Box(lo, hi, dtype=np.float64)
    obs = spaces.Dict({k: spaces.Box(lo, hi, dtype=np.float64) for k in GOAL_KEYS})
    return obs, spaces.Box(-1.0, 1.0, (box.shape[0],), dtype=np.float64)


def goal_observation(angle_deg: np.ndarray, target_deg: np.ndarray, low: np.ndarray,
                     high: np.ndarray) -> dict[str, np.ndarray]:
    """The goal view's observation of (B, n) angles and targets [deg], clipped to the space."""
    a = np.clip(np.asarray(angle_deg, dtype=np.float64) / 180.0, low, high)
    t = np.clip(np.asarray(target_deg, dtype=np.float64) / 180.0, low, high)
    return {"observation": a.astype(np.float32), "achieved_goal": a.astype(np.float32).copy(),
            "desired_goal": t.astype(np.float32)}


def make_goal_env(spec: ExperimentSpec, targets, n_envs: int, seed: int):
    """The SB3 vector env of the spec's goal view on ``targets`` (see :class:`GoalVecEnv`)."""
    return _goal_env_class()(spec, targets, n_envs, seed)


_GOAL_ENV = None


def _goal_env_class():
    global _GOAL_ENV
    if _GOAL_ENV is not None:
        return _GOAL_ENV
    # deferred: stable-baselines3 is the optional rl extra
    from stable_baselines3.common.vec_env import VecEnv

    class GoalVecEnv(CoreVecEnvMethods, VecEnv):
        """``n`` arms of the goal view as an SB3 VecEnv, stepped in one numpy pass (one ReachLoop
        of n runs). An episode is ``controller.episode_steps`` cycles, then a truncation (its
        last observation in ``info["terminal_observation"]``, bootstrapped); the next target is
        drawn and the arm starts where it is. Per joint: each episode drives one drawn joint,
        the others keep still. Each ended episode's targets.csv row is kept in :attr:`rows`."""

        def __init__(self, spec: ExperimentSpec, targets, n: int, seed: int) -> None:
            ctl = spec.controller
            self.core = ReachCore(spec, n, "train", "dense", None, None, targets)
            self.dof, self.reward_kind = self.core.dof, ctl.reward
            self.reach_deg = float(spec.metrics.reach_deg)
            self.episode_steps = int(ctl.episode_steps)
            self.per_joint = ctl.kind in JOINT_KINDS
            lo, hi = self.core.observation_space.low[:self.dof], self.core.observation_space.high[:self.dof]
            obs_space, act_space = goal_spaces(180.0 * lo, 180.0 * hi, self.per_joint)
            self._low, self._high = obs_space["observation"].low, obs_space["observation"].high
            self.render_mode = None
            super().__init__(n, obs_space, act_space)
            self._rng = np.random.default_rng(seed)
            self._joint = np.zeros(n, dtype=np.int64)
            self._t = np.zeros(n, dtype=np.int64)
            self._actions = np.zeros((n, act_space.shape[0]))
            self.rows: list[dict] = []  # each ended episode's targets.csv row (phase train)
            self.episodes = 0
            self.successes = 0

        def _start(self, b: int, keep_pose: bool) -> None:
            self.core.start(b, int(self._rng.integers(len(self.core.targets))), keep_pose)
            if self.per_joint:
                self._joint[b] = int(self._rng.integers(self.dof))
            self._t[b] = 0

        def _obs(self) -> dict[str, np.ndarray]:
            st = self.core.loop.state
            # the angles as the loop's sensors read them, as dreach/Reach-v0 observes them
            angle, target = self.core.loop.sensed(), st.target_full[:, :self.dof]
            if self.per_joint:
                rows = np.arange(self.num_envs)
                angle, target = angle[rows, self._joint][:, None], target[rows, self._joint][:, None]
            return goal_observation(angle, target, self._low, self._high)

        def compute_reward(self, achieved_goal, desired_goal, info) -> np.ndarray:
            """HER's reward of a (batch of) achieved and desired goals: :func:`goal_reward`."""
            return goal_reward(achieved_goal, desired_goal, self.reach_deg, self.reward_kind).astype(np.float32)

        def reset(self):
            for b in range(self.num_envs):
                self._start(b, False)
            return self._obs()

        def step_async(self, actions):
            self._actions = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1),
                                    -1.0, 1.0)

        def step_wait(self):
            if self.per_joint:
                full = np.zeros((self.num_envs, self.dof))
                full[np.arange(self.num_envs), self._joint] = self._actions[:, 0]
            else:
                full = self._actions
            _, _, terminated, truncated, ended = self.core.advance(full, with_info=False)
            self._t += 1
            obs = self._obs()
            reward = self.compute_reward(obs["achieved_goal"], obs["desired_goal"], None)
            success = reward == 0.0 if self.reward_kind == "sparse" else \
                -180.0 * reward < self.reach_deg
            # the loop's own end (its hold or timeout, only if episode_steps exceeds them) ends
            # the episode too
            done = (self._t >= self.episode_steps) | terminated | truncated
            infos = [{"is_success": bool(success[b])} for b in range(self.num_envs)]
            for b in np.flatnonzero(done):
                infos[b]["terminal_observation"] = {k: v[b].copy() for k, v in obs.items()}
                infos[b]["TimeLimit.truncated"] = True
                # the loop's own row if it ended the target, else the episode's cut short (not
                # reached by the full rule, whatever is_success says: no hold was asked for)
                self.rows.append(ended[b] if ended[b] is not None else self.core.loop.target_row_now(int(b)))
                self.episodes += 1
                self.successes += int(success[b])
                self._start(int(b), True)
            if done.any():
                obs = self._obs()
            return obs, reward, done, infos

    _GOAL_ENV = GoalVecEnv
    return GoalVecEnv

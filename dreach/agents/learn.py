"""An RL agent and its training envs: stable-baselines3 and torch made deterministic, the kinds'
defaults and a spec's hyper-parameters over them, the numpy vector env of ``n_envs`` arms over
:class:`~dreach.loop.actions.ReachCore`, and the agent built for learning or loading."""

from __future__ import annotations

import numpy as np

from ..exceptions import DreachError, SpecError
from ..loop.actions import ReachCore
from ..spec import GOAL_KINDS, JOINT_KINDS, RL_KINDS, ExperimentSpec
from .goal import make_goal_env
from .vec import CoreVecEnvMethods

# Defaults, chosen by measuring on the training split (docs/rl.md, "How the defaults were chosen").
DEFAULTS: dict[str, dict] = {
    "sac": {"n_envs": 4, "hyper": {"learning_rate": 1e-3, "buffer_size": 200_000, "learning_starts": 1000,
                                   "batch_size": 256, "tau": 0.005, "gamma": 0.98, "train_freq": 1,
                                   "gradient_steps": 4, "ent_coef": "auto", "net_arch": [64, 64]}},
    "td3": {"n_envs": 4, "hyper": {"learning_rate": 1e-3, "buffer_size": 200_000, "learning_starts": 1000,
                                   "batch_size": 256, "tau": 0.005, "gamma": 0.98, "train_freq": 1,
                                   "gradient_steps": 4, "action_noise_std": 0.1, "net_arch": [64, 64]}},
    "ppo": {"n_envs": 8, "hyper": {"learning_rate": 3e-4, "n_steps": 256, "batch_size": 256, "n_epochs": 10,
                                   "gamma": 0.98, "gae_lambda": 0.95, "clip_range": 0.2, "ent_coef": 0.0,
                                   "vf_coef": 0.5, "max_grad_norm": 0.5, "log_std_init": -1.0,
                                   "normalize": True, "net_arch": [64, 64]}},
}
# Goal-conditioned kinds (HER, future strategy): rl-baselines3-zoo's published FetchReach settings
# (docs/rl.md): one env, buffer 10^6, batch 256, gamma 0.95, lr 1e-3, 1000 random steps first,
# one gradient step per env step, 4 relabelled goals per transition, net [64, 64].
_HER = {"learning_rate": 1e-3, "buffer_size": 1_000_000, "learning_starts": 1000, "batch_size": 256,
        "tau": 0.005, "gamma": 0.95, "train_freq": 1, "gradient_steps": 1, "n_sampled_goal": 4,
        "net_arch": [64, 64]}
DEFAULTS["sac_her"] = {"n_envs": 1, "hyper": {**_HER, "ent_coef": "auto"}}
DEFAULTS["td3_her"] = {"n_envs": 1, "hyper": {**_HER, "action_noise_std": 0.1}}
DEFAULTS["tqc_her"] = {"n_envs": 1, "hyper": {**_HER, "ent_coef": "auto", "n_critics": 2,
                                              "n_quantiles": 25, "top_quantiles_to_drop_per_net": 2}}
for _kind in ("sac", "td3", "tqc"):
    DEFAULTS[f"{_kind}_her_joint"] = DEFAULTS[f"{_kind}_her"]
_INTS = {"buffer_size", "learning_starts", "batch_size", "train_freq", "gradient_steps", "n_steps",
         "n_epochs", "n_sampled_goal", "n_critics", "n_quantiles", "top_quantiles_to_drop_per_net"}
_ZERO_OK = {"learning_starts", "top_quantiles_to_drop_per_net"}  # 0: learn at once; TQC drops none


def require_sb3():
    """(stable_baselines3, torch), or a one-line DreachError saying how to install them."""
    try:
        # deferred: stable-baselines3 and torch are the optional rl extra
        import stable_baselines3
        import torch
    except ImportError:
        raise DreachError("controller.kind: an RL agent needs stable-baselines3 and torch; install "
                          "the extra: pip install 'dreach[rl]'") from None
    return stable_baselines3, torch


def resolved_hyper(spec: ExperimentSpec) -> tuple[int, dict]:
    """(n_envs, hyper-parameters) of the spec's agent: the kind's defaults with the spec's over
    them; SpecError naming the key for an unknown one or a value of the wrong type."""
    ctl = spec.controller
    if ctl is None or ctl.kind not in RL_KINDS:
        raise SpecError(f"controller.kind: {spec.learner}; allowed for an agent: {', '.join(RL_KINDS)}")
    base = DEFAULTS[ctl.kind]
    hyper = dict(base["hyper"])
    for key, value in ctl.hyper.items():
        if key not in hyper:
            raise SpecError(f"controller.hyper.{key}: unknown for {ctl.kind}; allowed: "
                            f"{', '.join(sorted(hyper))}")
        want = hyper[key]
        if key == "net_arch":
            ok = isinstance(value, list) and value and all(isinstance(v, int) and 1 <= v <= 4096
                                                           for v in value)
            what = "a list of layer widths 1-4096"
        elif key == "ent_coef" and ctl.kind in ("sac", "sac_her", "tqc_her", "sac_her_joint",
                                                "tqc_her_joint"):
            ok = value == "auto" or (isinstance(value, (int, float)) and not isinstance(value, bool)
                                     and value >= 0)
            what = "auto or a number >= 0"
        elif isinstance(want, bool):
            ok, what = isinstance(value, bool), "true or false"
        elif key in _INTS:
            least = 0 if key in _ZERO_OK else 1
            ok = isinstance(value, int) and not isinstance(value, bool) and value >= least
            what = f"an integer >= {least}"
        else:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) and np.isfinite(value)
            ok = ok and (value > 0 if key in ("learning_rate", "clip_range", "action_noise_std") else
                         0 <= value <= 1 if key in ("gamma", "gae_lambda", "tau") else True)
            what = "a finite number" + (" > 0" if key in ("learning_rate", "clip_range",
                                                           "action_noise_std") else
                                        " in 0-1" if key in ("gamma", "gae_lambda", "tau") else "")
        if not ok:
            raise SpecError(f"controller.hyper.{key}: {value!r}; allowed: {what} (default {want!r})")
        hyper[key] = value
    if "n_quantiles" in hyper and hyper["top_quantiles_to_drop_per_net"] >= hyper["n_quantiles"]:
        raise SpecError(f"controller.hyper.top_quantiles_to_drop_per_net: "
                        f"{hyper['top_quantiles_to_drop_per_net']}; allowed: 0-{hyper['n_quantiles'] - 1} "
                        f"(fewer than n_quantiles {hyper['n_quantiles']}: TQC keeps at least one)")
    n_envs = ctl.n_envs if ctl.n_envs is not None else base["n_envs"]
    _check_buffer_memory(ctl.kind, hyper, n_envs, spec.robot.dof)
    if ctl.kind == "ppo" and (hyper["n_steps"] * n_envs) % hyper["batch_size"]:
        raise SpecError(f"controller.hyper.batch_size: {hyper['batch_size']} does not divide n_steps x "
                        f"n_envs = {hyper['n_steps'] * n_envs}; allowed: a divisor of it")
    return n_envs, hyper


MAX_BUFFER_BYTES = 8 << 30  # a third of the 24 GiB a 2-core machine of this project has
MAX_LAYERS = 16


EMPTY_DICT_BYTES = 64  # sys.getsizeof({}) on CPython 3.9-3.13: HER keeps one per transition


def buffer_bytes(kind: str, hyper: dict, n_envs: int, dof: int) -> int:
    """Bytes of the agent's replay buffer (SAC, TD3: ``buffer_size`` transitions of observation
    and next observation in float64, action, reward, done and timeout in float32) or rollout buffer
    (PPO: ``n_steps`` x ``n_envs`` steps of observation and action in float64, six float32 per
    step); as stable-baselines3 allocates them (measured: 48 and 228 bytes a transition at 1 and 6
    DoF). HER's buffer holds three goal-view parts per observation and, per transition, its
    episode's start and length (int64) and an info dict (a pointer and an empty dict)."""
    obs = 2 * dof
    if kind in GOAL_KINDS:  # observation, achieved and desired goal; one joint per joint
        dof = 1 if kind in JOINT_KINDS else dof
        obs = 3 * dof
    if kind == "ppo":
        return int(hyper["n_steps"]) * int(n_envs) * (8 * (obs + dof) + 24)
    per = 16 * obs + 4 * dof + 12
    if kind in GOAL_KINDS:
        return int(hyper["buffer_size"]) * (per + 16 + 8 + EMPTY_DICT_BYTES) + 8 * int(n_envs)
    return int(hyper["buffer_size"]) * per


def _check_buffer_memory(kind: str, hyper: dict, n_envs: int, dof: int) -> None:
    """SpecError, with the figure, before an agent's buffer over :data:`MAX_BUFFER_BYTES` (or a
    network deeper than :data:`MAX_LAYERS`) is allocated."""
    if len(hyper["net_arch"]) > MAX_LAYERS:
        raise SpecError(f"controller.hyper.net_arch: {len(hyper['net_arch'])} layers; allowed: 1-"
                        f"{MAX_LAYERS} layer widths")
    need = buffer_bytes(kind, hyper, n_envs, dof)
    if need > MAX_BUFFER_BYTES:
        key = "n_steps" if kind == "ppo" else "buffer_size"
        per = need // (int(hyper[key]) * (n_envs if kind == "ppo" else 1))  # (HER's 8 n_envs: rounded off)
        most = MAX_BUFFER_BYTES // (per * (n_envs if kind == "ppo" else 1))
        raise SpecError(f"controller.hyper.{key}: {hyper[key]} needs a {need / 2**30:.1f} GiB "
                        f"{'rollout' if kind == 'ppo' else 'replay'} buffer ({per} bytes a "
                        f"{'step' if kind == 'ppo' else 'transition'} at {dof} DoF); allowed: at most "
                        f"{MAX_BUFFER_BYTES / 2**30:.0f} GiB, a {key} up to {most}")
    if kind != "ppo" and hyper["batch_size"] > hyper["buffer_size"]:
        raise SpecError(f"controller.hyper.batch_size: {hyper['batch_size']} is larger than "
                        f"buffer_size {hyper['buffer_size']}; allowed: up to buffer_size")


def deterministic_torch(torch) -> None:
    """One CPU thread and deterministic kernels: the same spec and seed give the same agent."""
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)


def _vec_env_base():
    # deferred: stable-baselines3 and torch are the optional rl extra
    from stable_baselines3.common.vec_env import VecEnv

    return VecEnv


def agent_box(lower_deg: np.ndarray, upper_deg: np.ndarray, observe_error: bool):
    """The observation space of sac, ppo and td3 for joints with these limits [deg]: angles and
    targets / 180 (dreach/Reach-v0's), then with ``observe_error`` each joint's error (target −
    angle) / 180."""
    # deferred: gymnasium's spaces are needed only for agents
    from gymnasium import spaces

    lo, hi = np.asarray(lower_deg, dtype=np.float64) / 180.0, np.asarray(upper_deg, dtype=np.float64) / 180.0
    low, high = [lo, lo], [hi, hi]
    if observe_error:
        low.append(lo - hi)
        high.append(hi - lo)
    return spaces.Box(np.concatenate(low), np.concatenate(high), dtype=np.float64)


def box_observation(angle_deg: np.ndarray, target_deg: np.ndarray, low: np.ndarray, high: np.ndarray,
                    observe_error: bool) -> np.ndarray:
    """(B, 2n or 3n) float32 observations of (B, n) angles and targets [deg] (see :func:`agent_box`)."""
    parts = [angle_deg, target_deg] + ([target_deg - angle_deg] if observe_error else [])
    return np.clip(np.concatenate(parts, axis=1) / 180.0, low, high).astype(np.float32)


def make_train_env(spec: ExperimentSpec, targets, n_envs: int, seed: int, reward: str):
    """The SB3 vector env of ``n_envs`` arms on ``targets`` (see :class:`TrainVecEnv`; the goal
    view for the goal-conditioned kinds, :mod:`.goal`)."""
    if spec.controller.kind in GOAL_KINDS:
        return make_goal_env(spec, targets, n_envs, seed)
    cls = _train_env_class()
    return cls(spec, targets, n_envs, seed, reward)


_TRAIN_ENV = None


def _train_env_class():
    global _TRAIN_ENV
    if _TRAIN_ENV is not None:
        return _TRAIN_ENV
    VecEnv = _vec_env_base()

    class TrainVecEnv(CoreVecEnvMethods, VecEnv):
        """``n`` arms of dreach/Reach-v0 as an SB3 VecEnv, stepped in one numpy pass (one
        ReachLoop of n runs). SB3's conventions: an ended episode's last observation is in
        ``info["terminal_observation"]`` and a timeout is ``TimeLimit.truncated``; the arm starts
        its next target at once, where it is (``keep_pose``). Each ended episode's targets.csv row
        is kept in :attr:`rows`."""

        def __init__(self, spec, targets, n, seed, reward):
            self.core = ReachCore(spec, n, "train", reward, None, None, targets)
            self.render_mode = None
            dof, space = self.core.dof, self.core.observation_space
            self._err = spec.controller.observe_error
            self._space = agent_box(180.0 * space.low[:dof], 180.0 * space.high[:dof], self._err)
            super().__init__(n, self._space, self.core.action_space)
            self._rng = np.random.default_rng(seed)
            self._actions = np.zeros((n, self.core.dof))
            self.rows: list[dict] = []
            self.env_steps = 0

        def _draw(self) -> int:
            return int(self._rng.integers(len(self.core.targets)))

        def reset(self):
            for b in range(self.num_envs):
                self.core.start(b, self._draw(), False)
            return self._obs()

        def _obs(self) -> np.ndarray:
            # the angles as the loop's sensors read them, as dreach/Reach-v0 observes them
            st, dof = self.core.loop.state, self.core.dof
            return box_observation(self.core.loop.sensed(), st.target_full[:, :dof], self._space.low,
                                   self._space.high, self._err)

        def step_async(self, actions):
            self._actions = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1),
                                    -1.0, 1.0)

        def step_wait(self):
            _, reward, terminated, truncated, rows = self.core.advance(self._actions, with_info=False)
            self.env_steps += self.num_envs
            done = terminated | truncated
            infos = [{} for _ in range(self.num_envs)]
            obs = self._obs()
            for b in np.flatnonzero(done):
                infos[b]["terminal_observation"] = obs[b].copy()
                infos[b]["TimeLimit.truncated"] = bool(truncated[b] and not terminated[b])
                if rows[b] is not None:
                    self.rows.append(rows[b])
                self.core.start(int(b), self._draw(), True)
            if done.any():
                obs = self._obs()
            return obs, reward.astype(np.float32), done, infos

    _TRAIN_ENV = TrainVecEnv
    return TrainVecEnv


OBS_CLIP = 10.0  # VecNormalize's defaults: a normalised observation is clipped to +-10
OBS_EPS = 1e-8


def normalized_env(spec: ExperimentSpec, env):
    """``env`` behind SB3's running normalisation of observations and rewards (PPO with
    ``hyper.normalize``, the default), else ``env`` itself."""
    _, hyper = resolved_hyper(spec)
    if not hyper.get("normalize"):
        return env
    # deferred: stable-baselines3 is the optional rl extra
    from stable_baselines3.common.vec_env import VecNormalize

    return VecNormalize(env, norm_obs=True, norm_reward=True, clip_obs=OBS_CLIP, gamma=hyper["gamma"],
                        epsilon=OBS_EPS)


def obs_norm(model) -> tuple[np.ndarray, np.ndarray] | None:
    """(mean, variance) of the observation normalisation an agent learned with (its
    VecNormalize's running statistics, or those read from its agent file), or None."""
    env = model.get_env() if hasattr(model, "get_env") else None
    rms = getattr(env, "obs_rms", None)
    if rms is not None:
        return np.asarray(rms.mean, dtype=np.float64), np.asarray(rms.var, dtype=np.float64)
    return getattr(model, "dreach_obs_norm", None)


def normalize_obs(obs: np.ndarray, norm: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
    """VecNormalize's transform of an observation batch (identity without statistics)."""
    if norm is None:
        return obs
    mean, var = norm
    return np.clip((obs - mean) / np.sqrt(var + OBS_EPS), -OBS_CLIP, OBS_CLIP).astype(np.float32)


def make_model(spec: ExperimentSpec, env, for_loading: bool = False):
    """A fresh SB3 agent of the spec's kind and hyper-parameters on ``env`` (CPU, seeded);
    ``for_loading``: with a one-transition replay buffer (a frozen agent never learns)."""
    sb3, torch = require_sb3()
    deterministic_torch(torch)
    # deferred: stable-baselines3 and torch are the optional rl extra
    from stable_baselines3.common.logger import Logger

    kind, seed = spec.controller.kind, spec.controller.seed
    _, hyper = resolved_hyper(spec)
    hyper = dict(hyper)
    policy_kwargs = {"net_arch": list(hyper.pop("net_arch"))}
    if for_loading and "buffer_size" in hyper:
        hyper["buffer_size"], hyper["learning_starts"] = 1, 0
    if kind in GOAL_KINDS:
        return _goal_model(spec, env, hyper, policy_kwargs, for_loading)
    if kind == "ppo":
        policy_kwargs["log_std_init"] = float(hyper.pop("log_std_init"))
        hyper.pop("normalize")
        model = sb3.PPO("MlpPolicy", env, seed=seed, device="cpu", verbose=0,
                        policy_kwargs=policy_kwargs, **hyper)
    elif kind == "td3":
        # deferred: stable-baselines3 and torch are the optional rl extra
        from stable_baselines3.common.noise import NormalActionNoise

        std = float(hyper.pop("action_noise_std"))
        dof = env.action_space.shape[0]
        hyper["action_noise"] = NormalActionNoise(np.zeros(dof), std * np.ones(dof))
        model = sb3.TD3("MlpPolicy", env, seed=seed, device="cpu", verbose=0,
                        policy_kwargs=policy_kwargs, **hyper)
    else:
        model = sb3.SAC("MlpPolicy", env, seed=seed, device="cpu", verbose=0,
                        policy_kwargs=policy_kwargs, **hyper)
    # a logger with no outputs: without one, learn() calls SB3's configure(folder=None), which
    # makes an empty tempdir/SB3-<date> folder every time (verbose 0 writes nothing into it)
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model




def _goal_model(spec: ExperimentSpec, env, hyper: dict, policy_kwargs: dict, for_loading: bool):
    """A goal-conditioned agent (SAC, TD3 or TQC on the Dict observation) learning through HER's
    replay buffer (future strategy); ``for_loading``: a plain one-transition buffer instead."""
    sb3, _ = require_sb3()
    # deferred: stable-baselines3 and torch are the optional rl extra
    from stable_baselines3 import HerReplayBuffer
    from stable_baselines3.common.logger import Logger

    algo = spec.controller.kind.split("_")[0]
    k = int(hyper.pop("n_sampled_goal"))
    if not for_loading:
        hyper["replay_buffer_class"] = HerReplayBuffer
        hyper["replay_buffer_kwargs"] = {"n_sampled_goal": k, "goal_selection_strategy": "future"}
    if algo == "td3":
        # deferred: stable-baselines3 and torch are the optional rl extra
        from stable_baselines3.common.noise import NormalActionNoise

        std = float(hyper.pop("action_noise_std"))
        n = env.action_space.shape[0]
        hyper["action_noise"] = NormalActionNoise(np.zeros(n), std * np.ones(n))
        cls = sb3.TD3
    elif algo == "tqc":
        cls = require_contrib().TQC
        policy_kwargs["n_critics"] = int(hyper.pop("n_critics"))
        policy_kwargs["n_quantiles"] = int(hyper.pop("n_quantiles"))
    else:
        cls = sb3.SAC
    model = cls("MultiInputPolicy", env, seed=spec.controller.seed, device="cpu", verbose=0,
                policy_kwargs=policy_kwargs, **hyper)
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def require_contrib():
    """sb3_contrib (TQC), or a one-line DreachError saying how to install it."""
    try:
        # deferred: sb3-contrib is the optional rl extra
        import sb3_contrib
    except ImportError:
        raise DreachError("controller.kind: a tqc agent needs sb3-contrib; install the extra: pip "
                          "install 'dreach[rl]'") from None
    return sb3_contrib

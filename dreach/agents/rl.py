"""Reinforcement-learning agents (stable-baselines3: SAC, PPO, TD3) on ``dreach/Reach-v0``, scored
as controllers by the same loop and row builder as the spiking networks.

An agent learns on the spec's training split: each episode one target drawn uniformly from it,
the arm starting where the last episode left it (a run's consecutive targets do so in the test),
``controller.n_envs`` arms stepped together in one numpy pass (:class:`TrainVecEnv`). It is then
frozen and drives a :class:`~dreach.loop.ReachLoop` on the test targets through
:class:`AgentController`: its deterministic action (a share of the speed limit per cycle) times
the limit is each joint's Δθ, so its ``targets.csv`` rows come from the very code that scores the
SNN and the IK controller.

Reproducible from spec and seed: SB3 is seeded with ``controller.seed`` (Python, numpy, torch),
the envs draw targets from ``numpy.random.default_rng(seed)``, torch runs on the CPU with one
thread and ``torch.use_deterministic_algorithms(True)``. "Environment steps used to learn" counts
every arm's cycles; CPU seconds are ``time.process_time()`` of the learning process.

Needs the ``rl`` extra (``pip install 'dreach[rl]'``); without it a one-line error says so.
"""

from __future__ import annotations

import io
import json
import time
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from ..exceptions import DreachError, SpecError, WeightsError
from ..files.io import (
    atomic_open,
    excerpt,
    package_versions,
    parse_json,
    read_input,
    read_upto,
    write_json_atomic,
    write_text_atomic,
)
from ..files.outdir import OutputDir
from ..files.signals import StopFlag
from ..loop import eval_phase
from ..loop.actions import ReachCore
from ..loop.build import command_targets, input_files, make_arms
from ..loop.controllers import StepOut
from ..loop.results import TARGET_COLUMNS, csv_header, csv_rows, summarize_targets, write_csv
from ..runs.experiment import ExperimentResult, MemorySink, Stage, run_stages, spec_sha256
from ..spec import RL_KINDS, ExperimentSpec, resolved_yaml

AGENT_FILE = "agent.zip"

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
                                   "net_arch": [64, 64]}},
}
_INTS = {"buffer_size", "learning_starts", "batch_size", "train_freq", "gradient_steps", "n_steps",
         "n_epochs"}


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
        elif key == "ent_coef" and ctl.kind == "sac":
            ok = value == "auto" or (isinstance(value, (int, float)) and not isinstance(value, bool)
                                     and value >= 0)
            what = "auto or a number >= 0"
        elif key in _INTS:
            ok = isinstance(value, int) and not isinstance(value, bool) and value >= (0 if key ==
                                                                                    "learning_starts" else 1)
            what = "an integer >= 1" if key != "learning_starts" else "an integer >= 0"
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
    n_envs = ctl.n_envs if ctl.n_envs is not None else base["n_envs"]
    _check_buffer_memory(ctl.kind, hyper, n_envs, spec.robot.dof)
    if ctl.kind == "ppo" and (hyper["n_steps"] * n_envs) % hyper["batch_size"]:
        raise SpecError(f"controller.hyper.batch_size: {hyper['batch_size']} does not divide n_steps x "
                        f"n_envs = {hyper['n_steps'] * n_envs}; allowed: a divisor of it")
    return n_envs, hyper


MAX_BUFFER_BYTES = 8 << 30  # a third of the 24 GiB a 2-core machine of this project has
MAX_LAYERS = 16


def buffer_bytes(kind: str, hyper: dict, n_envs: int, dof: int) -> int:
    """Bytes of the agent's replay buffer (SAC, TD3: ``buffer_size`` transitions of observation
    and next observation in float64, action, reward, done and timeout in float32) or rollout buffer
    (PPO: ``n_steps`` x ``n_envs`` steps of observation and action in float64, six float32 per
    step); as stable-baselines3 allocates them (measured: 48 and 228 bytes a transition at 1 and 6
    DoF)."""
    obs = 2 * dof
    if kind == "ppo":
        return int(hyper["n_steps"]) * int(n_envs) * (8 * (obs + dof) + 24)
    return int(hyper["buffer_size"]) * (16 * obs + 4 * dof + 12)


def _check_buffer_memory(kind: str, hyper: dict, n_envs: int, dof: int) -> None:
    """SpecError, with the figure, before an agent's buffer over :data:`MAX_BUFFER_BYTES` (or a
    network deeper than :data:`MAX_LAYERS`) is allocated."""
    if len(hyper["net_arch"]) > MAX_LAYERS:
        raise SpecError(f"controller.hyper.net_arch: {len(hyper['net_arch'])} layers; allowed: 1-"
                        f"{MAX_LAYERS} layer widths")
    need = buffer_bytes(kind, hyper, n_envs, dof)
    if need > MAX_BUFFER_BYTES:
        key = "n_steps" if kind == "ppo" else "buffer_size"
        per = need // (int(hyper[key]) * (n_envs if kind == "ppo" else 1))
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


# ----------------------------------------------------------------------------------- learning
def _vec_env_base():
    # deferred: stable-baselines3 and torch are the optional rl extra
    from stable_baselines3.common.vec_env import VecEnv

    return VecEnv


def make_train_env(spec: ExperimentSpec, targets, n_envs: int, seed: int, reward: str):
    """The SB3 vector env of ``n_envs`` arms on ``targets`` (see :class:`TrainVecEnv`)."""
    cls = _train_env_class()
    return cls(spec, targets, n_envs, seed, reward)


_TRAIN_ENV = None


def _train_env_class():
    global _TRAIN_ENV
    if _TRAIN_ENV is not None:
        return _TRAIN_ENV
    VecEnv = _vec_env_base()

    class TrainVecEnv(VecEnv):
        """``n`` arms of dreach/Reach-v0 as an SB3 VecEnv, stepped in one numpy pass (one
        ReachLoop of n runs). SB3's conventions: an ended episode's last observation is in
        ``info["terminal_observation"]`` and a timeout is ``TimeLimit.truncated``; the arm starts
        its next target at once, where it is (``keep_pose``). Each ended episode's targets.csv row
        is kept in :attr:`rows`."""

        def __init__(self, spec, targets, n, seed, reward):
            self.core = ReachCore(spec, n, "train", reward, None, None, targets)
            self.render_mode = None
            super().__init__(n, self.core.observation_space, self.core.action_space)
            self._rng = np.random.default_rng(seed)
            self._actions = np.zeros((n, self.core.dof))
            self.rows: list[dict] = []
            self.env_steps = 0

        def _draw(self) -> int:
            return int(self._rng.integers(len(self.core.targets)))

        def reset(self):
            for b in range(self.num_envs):
                self.core.start(b, self._draw(), False)
            return self.core.obs().astype(np.float32)

        def step_async(self, actions):
            self._actions = np.clip(np.asarray(actions, dtype=np.float64).reshape(self.num_envs, -1),
                                    -1.0, 1.0)

        def step_wait(self):
            obs, reward, terminated, truncated, rows = self.core.advance(self._actions, with_info=False)
            self.env_steps += self.num_envs
            done = terminated | truncated
            infos = [{} for _ in range(self.num_envs)]
            obs = obs.astype(np.float32)
            for b in np.flatnonzero(done):
                infos[b]["terminal_observation"] = obs[b].copy()
                infos[b]["TimeLimit.truncated"] = bool(truncated[b] and not terminated[b])
                if rows[b] is not None:
                    self.rows.append(rows[b])
                self.core.start(int(b), self._draw(), True)
            if done.any():
                obs = self.core.obs().astype(np.float32)
            return obs, reward.astype(np.float32), done, infos

        def close(self):
            self.core.close()

        def get_attr(self, attr_name, indices=None):
            return [getattr(self, attr_name)] * len(self._ix(indices))

        def set_attr(self, attr_name, value, indices=None):
            setattr(self, attr_name, value)

        def env_method(self, method_name, *args, indices=None, **kwargs):
            return [getattr(self, method_name)(*args, **kwargs)] * len(self._ix(indices))

        def env_is_wrapped(self, wrapper_class, indices=None):
            return [False] * len(self._ix(indices))

        def _ix(self, indices):
            if indices is None:
                return list(range(self.num_envs))
            return [indices] if isinstance(indices, int) else list(indices)

    _TRAIN_ENV = TrainVecEnv
    return TrainVecEnv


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
    if kind == "ppo":
        policy_kwargs["log_std_init"] = float(hyper.pop("log_std_init"))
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


@dataclass
class Snapshot:
    """The agent as it was after ``env_steps`` environment steps and ``cpu_s`` CPU seconds of
    learning (``agent``: the bytes of its agent file, see :func:`agent_bytes`)."""

    env_steps: int
    cpu_s: float
    agent: bytes


@dataclass
class LearnResult:
    """A learned agent, what it cost, its training episodes' rows and its snapshots."""

    model: object
    env_steps: int
    cpu_s: float
    wall_s: float
    train_rows: pd.DataFrame
    snapshots: list[Snapshot] = field(default_factory=list)
    interrupted: bool = False


def learn(spec: ExperimentSpec, train_targets, snapshots: tuple[int, ...] = (), stop=None) -> LearnResult:
    """Train the spec's agent for ``controller.budget_steps`` environment steps on
    ``train_targets``; keep the agent as it was at each of ``snapshots`` (steps, ascending;
    each taken at the first step count at or past it). A truthy ``stop`` (a signal) ends
    learning after the current step (``interrupted`` in the result)."""
    _, torch = require_sb3()
    # deferred: stable-baselines3 and torch are the optional rl extra
    from stable_baselines3.common.callbacks import BaseCallback

    n_envs, _ = resolved_hyper(spec)
    ctl = spec.controller
    env = make_train_env(spec, train_targets, n_envs, ctl.seed, ctl.reward)
    model = make_model(spec, env)
    want = sorted(int(s) for s in snapshots if 0 < s <= ctl.budget_steps)
    taken: list[Snapshot] = []
    cpu0, wall0 = time.process_time(), time.perf_counter()

    class Keep(BaseCallback):
        def _on_step(self) -> bool:
            while want and self.num_timesteps >= want[0]:
                want.pop(0)
                taken.append(Snapshot(int(self.num_timesteps), time.process_time() - cpu0,
                                      agent_bytes(self.model, spec)))
            return not stop

    try:
        model.learn(total_timesteps=ctl.budget_steps, callback=Keep())
    finally:
        env.close()
    cpu_s, wall_s = time.process_time() - cpu0, time.perf_counter() - wall0
    rows = pd.DataFrame(env.rows)
    if not rows.empty:
        rows["controller"], rows["seed"], rows["phase"] = ctl.kind, ctl.seed, "train"
        rows["reward"] = ctl.reward
    rows = rows.reindex(columns=TARGET_COLUMNS) if not rows.empty else pd.DataFrame(columns=TARGET_COLUMNS)
    return LearnResult(model, int(model.num_timesteps), cpu_s, wall_s, rows, taken,
                       interrupted=bool(stop) or model.num_timesteps < ctl.budget_steps)


# ----------------------------------------------------------------------------------- agent files
# An agent file is a zip of exactly two members: AGENT_JSON (dreach's settings: kind, DoF, layer
# widths) and POLICY_PTH (the policy's parameters: a dict of tensors, torch.save's format). It is
# read by ``torch.load(weights_only=True)``, whose unpickler builds tensors and plain containers
# only; the policy is rebuilt from the spec. stable-baselines3's own save is never loaded: its
# ``data`` member holds cloudpickle entries, which run code when read.
AGENT_FORMAT = "dreach-agent"
AGENT_FORMAT_VERSION = 1
AGENT_JSON = "agent.json"
POLICY_PTH = "policy.pth"
MAX_AGENT_BYTES = 1 << 30  # a 4096-wide, 6-DoF SAC policy is ~0.5 GiB of float32
MAX_AGENT_JSON_BYTES = 1 << 16


def agent_bytes(model, spec: ExperimentSpec) -> bytes:
    """The agent file of ``model`` (a learned agent of ``spec``): its settings and its policy's
    parameters, same bytes for the same parameters."""
    _, torch = require_sb3()
    _, hyper = resolved_hyper(spec)
    settings = {"format": AGENT_FORMAT, "format_version": AGENT_FORMAT_VERSION,
                "kind": spec.controller.kind, "dof": spec.robot.dof,
                "net_arch": list(hyper["net_arch"])}
    state = {k: v.detach().cpu().contiguous().clone() for k, v in model.policy.state_dict().items()}
    pth = io.BytesIO()
    torch.save(state, pth)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        for name, data in ((AGENT_JSON, (json.dumps(settings, indent=2, sort_keys=True) + "\n").encode()),
                           (POLICY_PTH, pth.getvalue())):
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.external_attr = 0o644 << 16
            zf.writestr(info, data)
    return buf.getvalue()


def _agent_members(raw: bytes, name: str, kind: str) -> dict[str, bytes]:
    """The two members of an agent file, each read within its bound (a member's stated size is not
    trusted: at most the bound plus one byte is inflated); WeightsError naming the file if it holds
    anything else."""
    give = f"give the {AGENT_FILE} of a `dreach train` with controller.kind {kind}"
    try:
        zf = zipfile.ZipFile(io.BytesIO(raw))
    except (zipfile.BadZipFile, OSError, ValueError, EOFError):
        raise WeightsError(f"{name}: not a dreach {kind} agent (not a zip file); {give}") from None
    with zf:
        names = zf.namelist()
        other = [n for n in names if n not in (AGENT_JSON, POLICY_PTH)]
        if other or len(names) != len(set(names)) or set(names) != {AGENT_JSON, POLICY_PTH}:
            what = (f"holds {excerpt(other[0])}" if other else
                    f"holds {', '.join(map(excerpt, names)) or 'nothing'}")
            raise WeightsError(f"{name}: not a dreach {kind} agent ({what}; a dreach agent file "
                               f"holds only {AGENT_JSON} and {POLICY_PTH}, and dreach never loads "
                               f"a stable-baselines3 save, whose data can run code); {give}")
        out = {}
        for member, limit in ((AGENT_JSON, MAX_AGENT_JSON_BYTES), (POLICY_PTH, MAX_AGENT_BYTES)):
            try:
                with zf.open(member) as fh:  # the stated size only sizes the first read
                    data = read_upto(fh, limit + 1, zf.getinfo(member).file_size + 1)
            except Exception as exc:  # noqa: BLE001 - a damaged member (bad CRC, method, ...)
                raise WeightsError(f"{name}: {member}: unreadable ({excerpt(str(exc) or type(exc).__name__, 80)}); "
                                   f"{give}") from None
            if len(data) > limit:
                raise WeightsError(f"{name}: {member}: inflates to more than {limit} bytes; a dreach "
                                   f"agent's {member} holds at most {limit}")
            out[member] = data
    return out


def load_agent(spec: ExperimentSpec, source: str | Path | bytes):
    """The agent of ``spec`` (its kind, DoF and layer widths) rebuilt from an agent file (a path
    or its bytes), on the CPU; WeightsError naming the file if it is not one of that agent. Nothing
    in the file is unpickled but tensors (``torch.load(weights_only=True)``)."""
    sb3, torch = require_sb3()
    deterministic_torch(torch)
    kind, dof = spec.controller.kind, spec.robot.dof
    _, hyper = resolved_hyper(spec)
    name = "agent" if isinstance(source, bytes) else str(source)
    if not isinstance(source, bytes):
        source = read_input(source, "agent", MAX_AGENT_BYTES, WeightsError)
    members = _agent_members(source, name, kind)
    settings = parse_json(members[AGENT_JSON], f"{name}: {AGENT_JSON}", WeightsError)
    if not isinstance(settings, dict) or settings.get("format") != AGENT_FORMAT \
            or settings.get("format_version") != AGENT_FORMAT_VERSION:
        raise WeightsError(f"{name}: {AGENT_JSON}: not a dreach agent's settings (format: "
                           f"{AGENT_FORMAT}, format_version: {AGENT_FORMAT_VERSION})")
    for key, want, field_ in (("kind", kind, "controller.kind"), ("dof", dof, "robot.dof"),
                              ("net_arch", list(hyper["net_arch"]), "controller.hyper.net_arch")):
        if settings.get(key) != want:
            raise WeightsError(f"{name}: an agent with {key} {excerpt(settings.get(key))}; the spec's "
                               f"{field_} is {want!r}")
    try:
        state = torch.load(io.BytesIO(members[POLICY_PTH]), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - whatever the restricted unpickler refuses
        first = (str(exc).splitlines() or [type(exc).__name__])[0]
        raise WeightsError(f"{name}: {POLICY_PTH}: not a dict of tensors ({excerpt(first, 100)}); "
                           "dreach reads tensors only") from None
    if not isinstance(state, dict) or not all(isinstance(k, str) and isinstance(v, torch.Tensor)
                                              for k, v in state.items()):
        raise WeightsError(f"{name}: {POLICY_PTH}: not a dict of named tensors")
    bad = next((k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all())),
               None)
    if bad is not None:
        raise WeightsError(f"{name}: {POLICY_PTH}: {excerpt(bad)} holds NaN or inf; allowed: finite "
                           "parameters")
    model = make_model(spec, _spaces_env(spec), for_loading=True)
    try:
        model.policy.load_state_dict(state, strict=True)
    except (RuntimeError, ValueError, TypeError) as exc:
        first = (str(exc).splitlines() or [""])[0] + " " + (str(exc).splitlines()[1:2] or [""])[0]
        raise WeightsError(f"{name}: {POLICY_PTH}: its parameters do not fit the spec's {kind} "
                           f"policy ({excerpt(first.strip(), 120)})") from None
    return model


def _spaces_env(spec: ExperimentSpec):
    """An SB3 vector env of one arm with the spaces of the spec's (never stepped): what an agent
    is rebuilt on."""
    # deferred: gymnasium's and stable-baselines3's env wrappers are needed only for agents
    import gymnasium as gym
    from gymnasium import spaces
    from stable_baselines3.common.vec_env import DummyVecEnv

    arm = make_arms(spec.model_copy(update={"robot": spec.robot.model_copy(update={"gui": False})}), 1)[0]
    try:
        lo, hi = arm.lower_deg[:spec.robot.dof] / 180.0, arm.upper_deg[:spec.robot.dof] / 180.0
    finally:
        arm.close()
    obs = spaces.Box(np.concatenate([lo, lo]), np.concatenate([hi, hi]), dtype=np.float64)
    act = spaces.Box(-1.0, 1.0, (spec.robot.dof,), dtype=np.float64)

    class Spaces(gym.Env):
        observation_space, action_space = obs, act

        def reset(self, *, seed=None, options=None):  # pragma: no cover - never stepped
            return obs.low.copy(), {}

        def step(self, action):  # pragma: no cover - never stepped
            raise DreachError("a rebuilt agent's env is not stepped")

    return DummyVecEnv([Spaces])


def check_agent_fits(model, spec: ExperimentSpec, name: str) -> None:
    """WeightsError unless the agent's spaces are those of the spec's arm and DoF."""
    dof = spec.robot.dof
    got_obs = tuple(model.observation_space.shape)
    got_act = tuple(model.action_space.shape)
    if got_obs != (2 * dof,) or got_act != (dof,):
        raise WeightsError(f"{name}: an agent for {got_act[0] if got_act else '?'} joints; the spec "
                           f"drives {dof} (robot.dof)")


# ----------------------------------------------------------------------------------- scoring
class AgentController:
    """A frozen SB3 agent as a loop controller: the observation of dreach/Reach-v0 built from the
    loop's angles and targets, ``predict(obs, deterministic=True)``, Δθ = action · speed limit."""

    def __init__(self, model, name: str, max_step_deg: np.ndarray, obs_low: np.ndarray,
                 obs_high: np.ndarray) -> None:
        self.model, self.name = model, name
        model.policy.set_training_mode(False)
        self.max_step_deg = np.asarray(max_step_deg, dtype=np.float64)
        self.low, self.high = obs_low, obs_high

    @classmethod
    def for_spec(cls, model, spec: ExperimentSpec, arm) -> AgentController:
        dof = spec.robot.dof
        lo, hi = arm.lower_deg[:dof] / 180.0, arm.upper_deg[:dof] / 180.0
        return cls(model, spec.controller.kind, np.asarray(arm.joint_step_deg, dtype=np.float64)[:dof],
                   np.concatenate([lo, lo]), np.concatenate([hi, hi]))

    def observation(self, angle_deg: np.ndarray, target_deg: np.ndarray) -> np.ndarray:
        raw = np.concatenate([angle_deg, target_deg], axis=1) / 180.0
        return np.clip(raw, self.low, self.high).astype(np.float32)

    def action(self, obs: np.ndarray) -> np.ndarray:
        """(B, dof) actions in [-1, 1]: ``model.predict(obs, deterministic=True)`` without its
        per-call overhead (the policy's own forward pass, then the same clip to the action box;
        the box is [-1, 1], so a squashed policy's unscaling is the identity)."""
        # deferred: stable-baselines3 and torch are the optional rl extra
        import torch

        with torch.no_grad():
            act = self.model.policy._predict(torch.as_tensor(obs), deterministic=True)
        return np.clip(act.cpu().numpy().astype(np.float64).reshape(obs.shape[0], -1), -1.0, 1.0)

    def step(self, active, angle_deg, target_deg, reward_up, reward_down, plastic,
             keep_traces=None) -> StepOut:
        """The agent's move for every active run (no learning)."""
        delta = self.action(self.observation(angle_deg, target_deg)) * self.max_step_deg
        delta = np.where(np.asarray(active, dtype=bool)[:, None], delta, 0.0)
        zeros = np.zeros_like(delta)
        return StepOut(delta, zeros.astype(np.int64), zeros.astype(np.int64), zeros, zeros, zeros)


def score_agent(spec: ExperimentSpec, model, test_targets) -> pd.DataFrame:
    """The agent frozen on ``test_targets`` by the spec's reach rules: the targets.csv rows (one
    run, seed ``controller.seed``), through the evaluation phase of ``dreach evaluate``."""
    seeds = [spec.controller.seed]
    arms = make_arms(spec, 1)
    try:
        ctrl = AgentController.for_spec(model, spec, arms[0])
        stage = Stage("test", spec.controller.kind, "test", [eval_phase(spec, len(test_targets), "frozen")],
                      agent=ctrl)
        sink = MemorySink(seeds=seeds, dof=spec.robot.dof)
        run_stages(spec, [stage], None, arms, {"test": test_targets}, seeds, sink, log_steps=False)
    finally:
        for arm in arms:
            arm.close()
    return sink.targets["test"].reset_index(drop=True)


# ----------------------------------------------------------------------------------- commands
def execute(spec: ExperimentSpec, out_dir: Path | None, command: str, weights=None,
            learning: str | None = None, resume: bool = False, overwrite: bool = False,
            make_datasets: bool = False, **_ignored):
    """``train`` / ``evaluate`` / ``run`` for a spec whose ``controller.kind`` is an RL agent.

    train: learn, write ``agent.zip`` (beside where the SNN's ``weights.npz`` goes) and the
    training episodes' rows; evaluate: score ``weights`` (an ``agent.zip``) frozen on the test
    targets, with the IK baseline if ``evaluation.baseline``; run: both. ``targets.csv``,
    ``spec.resolved.yaml``, ``learn.json`` (steps, CPU seconds) and the manifest as for the SNN;
    ``--resume`` is refused (an agent's learning is not checkpointed mid-way).
    """
    start = time.perf_counter()
    kind = spec.controller.kind
    if resume:
        raise SpecError(f"controller.kind: {kind}: --resume is not possible for an RL agent (its "
                        "learning is not checkpointed mid-way); start again with --overwrite")
    if command != "train" and (learning or spec.evaluation.learning) == "online":
        raise SpecError(f"evaluation.learning: online; an RL agent ({kind}) is scored frozen; "
                        "allowed: frozen")
    resolved_hyper(spec)
    require_sb3()
    do_train, do_eval = command in ("train", "run"), command in ("evaluate", "run")
    split_targets = command_targets(spec, command, make_datasets)
    model = None
    if command == "evaluate":
        if weights is None or isinstance(weights, dict):
            raise WeightsError(f"--weights: controller.kind {kind} is scored from an {AGENT_FILE} "
                               "(what `dreach train` writes), not SNN weights")
        model = weights if hasattr(weights, "policy") else load_agent(spec, weights)
        check_agent_fits(model, spec, str(weights))
    out = None
    if out_dir is not None:
        agent_in = weights if isinstance(weights, (str, Path)) else None
        out = OutputDir.claim(out_dir, command, spec_sha256(spec), overwrite=overwrite,
                              planned=("targets.csv", AGENT_FILE, "spec.resolved.yaml", "learn.json"),
                              inputs=(agent_in, *input_files(spec)), resumable=False)
    try:
        frames, info, interrupted = [], {}, False
        with StopFlag() as stop:
            if do_train:
                res = learn(spec, split_targets["train"], stop=stop)
                model, interrupted = res.model, res.interrupted
                frames.append(res.train_rows)
                info = {"env_steps": res.env_steps, "cpu_s": round(res.cpu_s, 3),
                        "wall_s": round(res.wall_s, 3)}
                if out is not None and not interrupted:
                    with atomic_open(out.path(AGENT_FILE), "wb") as fh:
                        fh.write(agent_bytes(model, spec))
            if do_eval and not interrupted:
                seeds = [spec.controller.seed]
                phase = eval_phase(spec, len(split_targets["test"]), "frozen")
                arms = make_arms(spec, 1)
                try:
                    stages = [Stage("test", kind, "test", [phase],
                                    agent=AgentController.for_spec(model, spec, arms[0]))]
                    if spec.evaluation.baseline:
                        stages.append(Stage("ik", "ik", "test", [phase]))
                    sink = MemorySink(seeds=seeds, dof=spec.robot.dof)
                    _, cut = run_stages(spec, stages, None, arms, split_targets, seeds, sink, stop=stop,
                                        log_steps=False)
                finally:
                    for arm in arms:
                        arm.close()
                interrupted = cut is not None
                frames += [sink.targets[s.name] for s in stages if s.name in sink.targets]
        frames = [f for f in frames if not f.empty]
        targets = (pd.concat(frames, ignore_index=True) if frames
                   else pd.DataFrame(columns=TARGET_COLUMNS)).reindex(columns=TARGET_COLUMNS)
        if out is not None:
            write_csv(targets, out.path("targets.csv"))
            write_text_atomic(out.path("spec.resolved.yaml"), resolved_yaml(spec))
            n_envs, hyper = resolved_hyper(spec)
            write_json_atomic(out.path("learn.json"), {
                "controller": kind, "seed": spec.controller.seed, "n_envs": n_envs, "hyper": hyper,
                "budget_steps": spec.controller.budget_steps, **info,
                "versions": package_versions("dreach", "stable-baselines3", "torch", "numpy")})
            out.update(status="interrupted" if interrupted else "complete",
                       wall_s=round(time.perf_counter() - start, 3))
            targets = pd.read_csv(out.root / "targets.csv")
        else:  # the values the file would hold (its float format), as for the SNN in memory
            targets = pd.read_csv(io.StringIO(csv_header(TARGET_COLUMNS) + csv_rows(targets)))
    finally:
        if out is not None:
            out.release()
    result = ExperimentResult(out.root if out is not None else None, targets, summarize_targets(targets),
                              interrupted, time.perf_counter() - start,
                              signum=(stop.signum or 2) if interrupted else None, agent=model)
    return result

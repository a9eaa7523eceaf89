"""An agent's file, ``agent.zip``: its settings (``agent.json``) and its policy's tensors
(``policy.pth``), read back without unpickling anything but tensors."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np

from ..exceptions import DreachError, WeightsError
from ..files.io import (
    excerpt,
    parse_json,
    read_input,
    read_upto,
)
from ..loop.build import make_arms
from ..spec import GOAL_KINDS, JOINT_KINDS, ExperimentSpec
from .goal import goal_spaces
from .learn import agent_box, deterministic_torch, make_model, obs_norm, require_sb3, resolved_hyper

AGENT_FILE = "agent.zip"
# An agent file is a zip of exactly two members: AGENT_JSON (dreach's settings: kind, DoF, layer
# widths) and POLICY_PTH (the policy's parameters: a dict of tensors, torch.save's format). It is
# read by ``torch.load(weights_only=True)``, whose unpickler builds tensors and plain containers
# only; the policy is rebuilt from the spec. stable-baselines3's own save is never loaded: its
# ``data`` member holds serialized Python objects, which run code when read.
AGENT_FORMAT = "dreach-agent"
AGENT_FORMAT_VERSION = 1
AGENT_JSON = "agent.json"
POLICY_PTH = "policy.pth"
NORM_MEAN, NORM_VAR = "obs_norm.mean", "obs_norm.var"  # a normalised agent's statistics
MAX_AGENT_BYTES = 1 << 30  # a 4096-wide, 6-DoF SAC policy is ~0.5 GiB of float32
MAX_AGENT_JSON_BYTES = 1 << 16


def agent_bytes(model, spec: ExperimentSpec) -> bytes:
    """The agent file of ``model`` (a learned agent of ``spec``): its settings and its policy's
    parameters, same bytes for the same parameters."""
    _, torch = require_sb3()
    _, hyper = resolved_hyper(spec)
    settings = {"format": AGENT_FORMAT, "format_version": AGENT_FORMAT_VERSION,
                "kind": spec.controller.kind, "dof": spec.robot.dof,
                "net_arch": list(hyper["net_arch"]),
                "observe_error": bool(spec.controller.observe_error),
                "normalize": bool(hyper.get("normalize", False))}
    state = {k: v.detach().cpu().contiguous().clone() for k, v in model.policy.state_dict().items()}
    norm = obs_norm(model)
    if settings["normalize"]:
        if norm is None:
            raise WeightsError(f"controller.kind {spec.controller.kind}: an agent without its "
                               "observation statistics (hyper.normalize) cannot be written")
        state[NORM_MEAN], state[NORM_VAR] = (torch.as_tensor(np.asarray(x, dtype=np.float64)) for x in norm)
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
                              ("net_arch", list(hyper["net_arch"]), "controller.hyper.net_arch"),
                              ("observe_error", bool(spec.controller.observe_error),
                               "controller.observe_error"),
                              ("normalize", bool(hyper.get("normalize", False)),
                               "controller.hyper.normalize")):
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
    norm = None
    if hyper.get("normalize"):
        mean, var = state.pop(NORM_MEAN, None), state.pop(NORM_VAR, None)
        n = int(np.prod(_shapes(agent_spaces(spec, np.zeros(dof), np.ones(dof))[0])))
        if mean is None or var is None or tuple(mean.shape) != (n,) or tuple(var.shape) != (n,) \
                or bool((var < 0).any()):
            raise WeightsError(f"{name}: {POLICY_PTH}: no observation statistics ({NORM_MEAN}, "
                               f"{NORM_VAR}: {n} values each, variance >= 0) for a normalised agent")
        norm = (mean.double().numpy().copy(), var.double().numpy().copy())
    model = make_model(spec, _spaces_env(spec), for_loading=True)
    model.dreach_obs_norm = norm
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
    from stable_baselines3.common.vec_env import DummyVecEnv

    arm = make_arms(spec.model_copy(update={"robot": spec.robot.model_copy(update={"gui": False})}), 1)[0]
    try:
        lo, hi = arm.lower_deg[:spec.robot.dof] / 180.0, arm.upper_deg[:spec.robot.dof] / 180.0
    finally:
        arm.close()
    obs, act = agent_spaces(spec, 180.0 * lo, 180.0 * hi)

    class Spaces(gym.Env):
        observation_space, action_space = obs, act

        def reset(self, *, seed=None, options=None):  # pragma: no cover - never stepped
            return obs.low.copy(), {}

        def step(self, action):  # pragma: no cover - never stepped
            raise DreachError("a rebuilt agent's env is not stepped")

    return DummyVecEnv([Spaces])


def agent_spaces(spec: ExperimentSpec, lower_deg: np.ndarray, upper_deg: np.ndarray):
    """(observation space, action space) of the spec's agent for joints with these limits."""
    kind = spec.controller.kind
    if kind in GOAL_KINDS:
        return goal_spaces(lower_deg, upper_deg, kind in JOINT_KINDS)
    # deferred: gymnasium's spaces are needed only for agents
    from gymnasium import spaces

    return (agent_box(lower_deg, upper_deg, spec.controller.observe_error),
            spaces.Box(-1.0, 1.0, (len(lower_deg),), dtype=np.float64))


def _shapes(space) -> object:
    if hasattr(space, "spaces"):
        return {k: tuple(v.shape) for k, v in space.spaces.items()}
    return tuple(space.shape)


def check_agent_fits(model, spec: ExperimentSpec, name: str) -> None:
    """WeightsError unless the agent's spaces are those of the spec's arm and DoF."""
    dof = spec.robot.dof
    want_obs, want_act = agent_spaces(spec, np.zeros(dof), np.ones(dof))
    got_act = tuple(model.action_space.shape)
    if _shapes(model.observation_space) != _shapes(want_obs) or got_act != tuple(want_act.shape):
        raise WeightsError(f"{name}: an agent for {got_act[0] if got_act else '?'} joints; the spec "
                           f"drives {dof} (robot.dof)")



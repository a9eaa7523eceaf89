"""Experiment specs: one pydantic schema for everything an experiment needs, read from YAML.

Every model forbids unknown keys and is frozen. Field names carry their units (``_ms``, ``_pa``,
``_pf``, ``_mv``, ``_deg``, ``_m``, ``_rad``, ``_hz``). Defaults are the paper's values
(section III for the network, section IV-B for the metrics) unless a field's description says
otherwise. ``load_spec`` turns every problem into a one-line :class:`SpecError` naming the file,
the field's path in the YAML, the value given and what is allowed.

One module because the sections nest into :class:`ExperimentSpec` and its validators reach across
them (a preset's loop rules move into ``loop``, a sweep is checked against the robot); the YAML
reading at the end (``parse_yaml`` to ``resolved_yaml``) exists only for these models.
"""

from __future__ import annotations

import math
import os
import re
from pathlib import Path
from typing import Annotated, Any, Literal, get_args

import yaml
from pydantic import (
    AliasChoices,
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_serializer,
    model_validator,
)

from ..exceptions import DreachError, RobotError, SpecError
from ..files.io import excerpt, read_input
from ..urdf.describe import BUILTIN, builtin_robot, describe, user_robot

UR5_DOF = 6
CHAIN_MAX_DOF = 4096

# Sizes beyond these are refused with the limit named (a typo, not an experiment).
MAX_TARGETS = 1_000_000
MAX_STEPS = 1_000_000_000
MAX_RUNS = 1024
MAX_SEED = 2**63 - 1
MAX_POPULATION = 10_000

PositiveMs = Annotated[float, Field(gt=0.0)]
PositiveInt = Annotated[int, Field(gt=0)]
TargetCount = Annotated[int, Field(gt=0, le=MAX_TARGETS)]
StepCount = Annotated[int, Field(gt=0, le=MAX_STEPS)]


def _allows_bool(annotation: Any) -> bool:
    """Whether a field's type takes a boolean (bool itself, or Any, inside any wrapper)."""
    if annotation is bool or annotation is Any:
        return True
    return any(_allows_bool(a) for a in get_args(annotation))


def _holds_bool(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    if isinstance(value, list | tuple):
        return any(_holds_bool(v) for v in value)
    return False


class SpecModel(BaseModel):
    # floats are finite everywhere (no field documents NaN or inf)
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_for_numbers(cls, value: Any, info: Any) -> Any:
        """``dof: yes`` is not 1: a boolean is refused where the field does not take one."""
        field = cls.model_fields.get(info.field_name) if info.field_name else None
        if field is not None and _holds_bool(value) and not _allows_bool(field.annotation):
            raise ValueError("a boolean is not allowed here; give a number or a name")
        return value


# --------------------------------------------------------------------------------------- robot
class RobotSpec(SpecModel):
    """Which arm, how many joints the network drives, and how the arm is stepped.

    ``kind: urdf`` takes either ``name`` (a built-in arm of example-robot-data, see ``dreach
    robots``) or ``path`` + ``tool_link`` (+ optionally ``joints``, every movable joint between
    the URDF's root and the tool) for a user's own URDF; ``dof`` then defaults to all its joints.
    """

    kind: Literal["ur5", "chain", "urdf"] = Field(
        "ur5", description="the UR5, a generated serial chain, or an arm from a URDF"
    )
    name: str | None = Field(None, description="urdf: a built-in robot (dreach robots)")
    path: str | None = Field(None, description="urdf: a URDF file (package:// meshes resolved)")
    tool_link: str | None = Field(None, description="urdf with path: the tool frame's link")
    joints: list[str] | None = Field(
        None, description="urdf with path: the joints between base and tool (default: all)"
    )
    dof: int = Field(
        UR5_DOF,
        validation_alias=AliasChoices("dof", "controlled_joints"),
        ge=1,
        le=CHAIN_MAX_DOF,
        description="ur5 and urdf: joints the SNN drives (the first k; the others sit at their IK "
        "angle; urdf default: all); chain: number of revolute joints (1-4096)",
    )
    stepping: Literal["kinematic", "dynamic"] = Field(
        "kinematic",
        description="kinematic: joints placed, speed limit enforced; dynamic: pybullet position "
        "control stepped for the 150 ms of a cycle",
    )
    max_speed_deg_s: float = Field(
        180.0, gt=0.0, description="joint speed limit (UR5: 180 deg/s; a URDF's own lower limits apply too)"
    )
    gui: bool = Field(False, description="open the pybullet GUI (needs a display)")

    @model_validator(mode="before")
    @classmethod
    def _urdf_dof_default(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("kind") == "urdf" and not {"dof", "controlled_joints"} & set(data):
            try:
                data = {**data, "dof": _describe_fields(data).n_joints}
            except DreachError as exc:
                raise ValueError(str(exc)) from None
        return data

    @model_validator(mode="after")
    def _dof_fits_robot(self) -> RobotSpec:
        if self.kind == "ur5" and self.dof > UR5_DOF:
            raise ValueError(f"dof {self.dof} is out of range for the ur5; allowed: 1-{UR5_DOF}")
        if self.kind != "urdf":
            extra = [k for k in ("name", "path", "tool_link", "joints") if getattr(self, k) is not None]
            if extra:
                raise ValueError(f"{extra[0]} is only for kind: urdf")
            return self
        try:
            robot = _describe_fields(self.model_dump())
        except DreachError as exc:
            raise ValueError(str(exc)) from None
        if self.dof > robot.n_joints:
            raise ValueError(f"dof {self.dof} is out of range for {robot.name}; allowed: 1-{robot.n_joints}")
        return self

    @property
    def n_joints(self) -> int:
        """Joints of the arm model (6 for the UR5 whatever ``dof`` is)."""
        if self.kind == "urdf":
            return describe(self).n_joints
        return UR5_DOF if self.kind == "ur5" else self.dof


def _describe_fields(data: dict):
    """The robot of a ``kind: urdf`` mapping (RobotError on a bad one)."""
    name, path = data.get("name"), data.get("path")
    if (name is None) == (path is None):
        raise RobotError("kind urdf needs exactly one of name (a built-in robot) or path (a URDF file)")
    if name is not None:
        if data.get("tool_link") is not None or data.get("joints") is not None:
            raise RobotError(f"tool_link and joints are only for path; {name} has its own "
                             "(dreach robots lists them)")
        if name not in BUILTIN:
            raise RobotError(f"unknown robot {name!r}; allowed: {', '.join(BUILTIN)}")
        return builtin_robot(name)
    if not isinstance(path, str) or not isinstance(data.get("tool_link"), str):
        raise RobotError("kind urdf with path needs tool_link (the tool frame's link)")
    joints = data.get("joints")
    if joints is not None and not (isinstance(joints, list) and all(isinstance(j, str) for j in joints)):
        raise RobotError("joints must be a list of joint names")
    return user_robot(path, data["tool_link"], None if joints is None else tuple(joints))


# ------------------------------------------------------------------------------------- dataset
class IKSpec(SpecModel):
    """Inverse-kinematics tolerances and effort (defaults: the Trac-IK benchmark protocol's)."""

    pos_tol_m: float = Field(1e-5, gt=0.0, description="position error accepted")
    rot_tol_rad: float = Field(1e-5, gt=0.0, description="orientation error accepted")
    restarts: int = Field(30, ge=1, le=100_000, description="random restarts before giving up")
    max_iters: int = Field(200, ge=1, le=1_000_000, description="solver iterations per restart")


class DatasetSplitSpec(SpecModel):
    """One dataset split: how many targets, its seed and where its CSV lives."""

    n: TargetCount = Field(100, description="number of targets")
    seed: int = Field(0, ge=0, le=MAX_SEED, description="sampling seed")
    path: str = Field(..., description="CSV path (a JSON sidecar sits beside it)")


class DatasetSpec(SpecModel):
    """How target poses are sampled (paper section IV-A) and which files hold them."""

    train: DatasetSplitSpec = DatasetSplitSpec(n=100, seed=1, path="data/ur5_train.csv")
    test: DatasetSplitSpec = DatasetSplitSpec(n=100, seed=2, path="data/ur5_test.csv")
    position_box_m: tuple[float, float] | None = Field(
        None, description="x, y and z drawn uniformly in this range; default: the UR5's [-0.6, 0.6] "
        "(the paper's), other arms their sampled workspace box (dreach robots)"
    )
    orientation: Literal["paper", "so3"] = Field(
        "paper", description="paper: roll/pitch/yaw uniform in +-orientation_range_rad; so3: uniform"
    )
    orientation_range_rad: float = Field(0.6, gt=0.0, le=math.pi)
    ik: IKSpec = IKSpec()
    goal: Literal["pose", "position"] = Field(
        "pose", description="pose: each sampled pose solved in full; position: the sampled "
        "position solved with the orientation free (the CSV then holds the orientation found)"
    )

    @model_serializer(mode="wrap")
    def _drop_default_goal(self, handler):
        # goal: pose is left out, so specs and sidecars from before the field dump the same
        data = handler(self)
        if isinstance(data, dict) and data.get("goal") == "pose":
            data.pop("goal")
        return data

    @model_validator(mode="after")
    def _box_ordered(self) -> DatasetSpec:
        if self.position_box_m is not None and not self.position_box_m[0] < self.position_box_m[1]:
            raise ValueError(f"position_box_m must be [low, high] with low < high, got "
                             f"{list(self.position_box_m)}")
        if self.train.path == self.test.path:
            raise ValueError("train.path and test.path must differ (the sets are disjoint)")
        return self


# ------------------------------------------------------------------------------------- network
class NeuronSpec(SpecModel):
    """``iaf_psc_exp`` parameters (NEST names, units in the suffix). Defaults: paper section III."""

    e_l_mv: float = -70.0
    c_m_pf: float = Field(250.0, gt=0.0)
    tau_m_ms: PositiveMs = 10.0
    t_ref_ms: float = Field(2.0, ge=0.0)
    v_th_mv: float = -55.0
    v_reset_mv: float = -70.0
    tau_syn_ex_ms: PositiveMs = 2.0
    tau_syn_in_ms: PositiveMs = 2.0
    i_e_pa: float = 0.0

    @model_validator(mode="after")
    def _reset_below_threshold(self) -> NeuronSpec:
        if self.v_reset_mv >= self.v_th_mv:
            raise ValueError(
                f"v_reset_mv ({self.v_reset_mv}) must be below v_th_mv ({self.v_th_mv})"
            )
        return self


class SynapseSpec(SpecModel):
    """``stdp_dopamine_synapse`` parameters (paper section III) plus delay and initial weights."""

    w_min: float = Field(10.0, description="Wmin (pA)")
    w_max: float = Field(1000.0, description="Wmax (pA)")
    a_plus: float = Field(1.2, ge=0.0)
    a_minus: float = Field(1.1, ge=0.0)
    tau_plus_ms: PositiveMs = 20.0
    tau_minus_ms: PositiveMs = Field(20.0, description="the postsynaptic neuron's tau_minus")
    tau_c_ms: PositiveMs = 150.0
    tau_n_ms: PositiveMs = 10.0
    b: float = Field(0.0, description="dopamine baseline")
    delay_ms: float = Field(1.0, gt=0.0, description="dendritic delay")
    w_init_min: float = Field(10.0, description="initial weights uniform in [w_init_min, w_init_max]")
    w_init_max: float = Field(40.0)

    @model_validator(mode="after")
    def _bounds_ordered(self) -> SynapseSpec:
        if self.w_min > self.w_max:
            raise ValueError(f"w_min ({self.w_min}) must not exceed w_max ({self.w_max})")
        if not self.w_min <= self.w_init_min <= self.w_init_max <= self.w_max:
            raise ValueError(
                "initial weights must satisfy w_min <= w_init_min <= w_init_max <= w_max, got "
                f"{self.w_min} <= {self.w_init_min} <= {self.w_init_max} <= {self.w_max}"
            )
        return self


class PopulationSizes(SpecModel):
    """Neurons per population of one joint's network."""

    sensory: int = Field(20, gt=0, le=MAX_POPULATION, description="per sensory population "
                         "(smaller, greater)")
    action: int = Field(20, gt=0, le=MAX_POPULATION, description="per action population (up, down)")
    reward: int = Field(10, gt=0, le=MAX_POPULATION, description="per reward population (up, down)")


class PoissonDrive(SpecModel):
    """A Poisson spike source: rate per target neuron and the weight of each spike."""

    rate_hz: float = Field(..., ge=0.0)
    weight_pa: float


class SubtractSpec(SpecModel):
    """The STICK subtract block and the angle range its interval code spans."""

    angle_min_deg: float = Field(-360.0, description="angle encoded as value 0")
    angle_max_deg: float = Field(360.0, description="angle encoded as value 1")
    t_min_ms: PositiveMs = 10.0
    t_cod_ms: PositiveMs = 100.0
    t_syn_ms: PositiveMs = 1.0
    t_neu_ms: PositiveMs = Field(0.1, description="STICK's T_neu, rounded up to the 0.1 ms grid")
    v_t_mv: float = Field(10.0, gt=0.0)

    @model_validator(mode="after")
    def _range_ordered(self) -> SubtractSpec:
        if not self.angle_min_deg < self.angle_max_deg:
            raise ValueError("angle_min_deg must be below angle_max_deg")
        return self


# Parameter presets: ``paper`` is the paper's section III exactly as printed (the field defaults);
# ``dreach`` holds our departures from it, each measured in docs/presets.md. A preset only changes
# defaults: a value written in the spec always wins.
NETWORK_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    # b > 0: co-active synapses that go unrewarded are depressed (dw = c (n - b)); with b = 0
    # every co-active pathway only grows, all four saturate at Wmax and the arm stalls.
    # reward_scale_deg 3 and a gentler reward drive (60 pA, with b halved to keep its share of
    # the dopamine): the ~100 cycles of oscillation at a reached target earn small, frequent
    # rewards that otherwise leave the pathways a random snapshot (docs/fig8_analysis.md).
    # rest_after_hold_steps: a joint that has held its own target while the others still settle
    # otherwise keeps learning from tiny moves against the depression b and can unlearn a
    # direction (docs/fig8_analysis.md).
    "dreach": {"synapse": {"b": 0.05}, "reward_drive": {"rate_hz": 300.0, "weight_pa": 60.0}},
}
# graded: dreach's values, and the state drive (and the exploration) follow the magnitude of the
# subtract block's output instead of only its sign (docs/precision.md). While a network learns its
# babbling stays at dreach's full rate (learning_floor 1): a joint that never overshoots would
# otherwise learn only the directions it travels, and one resting at its target nothing new.
NETWORK_PRESETS["graded"] = {**NETWORK_PRESETS["dreach"],
                             "gain_deg_per_spike": 0.0075,
                             "graded_state": {"full_deg": 30.0, "min_rate_hz": 950.0,
                                              "exploration": True, "learning_floor": 1.0}}
# graded_fine: graded on a 0.05 ms grid, so one step of the subtract block's interval code is 0.36
# instead of 0.72 deg (T_neu one grid step, or differences below it get no answer), with a lower
# floor so that the smallest move fits in it; twice the simulation cost (docs/precision.md).
NETWORK_PRESETS["graded_fine"] = {**NETWORK_PRESETS["graded"], "resolution_ms": 0.05,
                                  "subtract": {"t_neu_ms": 0.05},  # one grid step, as on 0.1 ms
                                  "graded_state": {"full_deg": 30.0, "min_rate_hz": 850.0,
                                                   "exploration": True, "learning_floor": 1.0}}
# The same presets' rules of the closed loop (the ``loop`` section; see the comment above).
LOOP_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "dreach": {"reward_scale_deg": 3.0, "rest_after_hold_steps": 50},
}
LOOP_PRESETS["graded"] = dict(LOOP_PRESETS["dreach"])
LOOP_PRESETS["graded_fine"] = dict(LOOP_PRESETS["dreach"])
# Keys that sat in ``network`` before the ``loop`` section existed: still read there, and moved.
LOOP_KEYS_ONCE_IN_NETWORK = ("reward_scale_deg", "rest_after_hold_steps")


def _deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _deep_merge(out[key], value)
        else:
            out[key] = value
    return out


class GradedStateSpec(SpecModel):
    """A state drive graded by the subtract block's output: its rate follows |angle - target|.

    The block encodes the difference in the interval between its two output spikes (T_min +
    |x1 - x2| T_cod); that magnitude |delta|, latched with the sign, sets the Poisson rate of the
    state drive onto the driven sensory population: 0 at |delta| = 0, else min_rate_hz +
    (state_drive.rate_hz - min_rate_hz) * min(1, |delta| / full_deg).
    """

    full_deg: float = Field(10.0, gt=0.0, description="|delta| from which the drive is at full rate")
    min_rate_hz: float = Field(
        1000.0, ge=0.0, description="rate at the smallest nonzero |delta| (about the sensory "
        "neurons' threshold rate: below it they stay silent)")
    exploration: bool = Field(
        True, description="scale the exploration drive onto the action populations by the same "
        "factor (babbling that fades as the joint nears its target)")
    learning_floor: float = Field(
        0.0, ge=0.0, le=1.0, description="while a network learns (plastic), its exploration "
        "factor is at least this (babbling at the target too); 0: none")


class NetworkSpec(SpecModel):
    """The per-joint network (paper Fig. 2) and how it is simulated."""

    backend: Literal["numba", "nest"] = Field("numba", description="simulator")
    preset: Literal["paper", "dreach", "graded", "graded_fine"] = Field(
        "paper",
        description="parameter preset for every field not given: paper (section III as printed), "
        "dreach (our tuned departures), graded (dreach with a state drive graded by the "
        "subtract block's output magnitude) or graded_fine (graded on a 0.05 ms grid), "
        "docs/presets.md",
    )

    @model_validator(mode="before")
    @classmethod
    def _apply_preset(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("preset") in NETWORK_PRESETS:
            return _deep_merge(NETWORK_PRESETS[data["preset"]], data)
        return data
    resolution_ms: PositiveMs = Field(0.1, description="integration step")
    step_ms: PositiveMs = Field(150.0, description="one control cycle")
    gain_deg_per_spike: float = Field(0.005, gt=0.0, description="decoder: dtheta = gain*(S_up-S_down)")
    populations: PopulationSizes = PopulationSizes()
    sensory_neuron: NeuronSpec = NeuronSpec(c_m_pf=100.0, tau_m_ms=10.0)
    action_neuron: NeuronSpec = NeuronSpec(c_m_pf=50.0, tau_m_ms=50.0)
    reward_neuron: NeuronSpec = NeuronSpec(c_m_pf=50.0, tau_m_ms=50.0)
    synapse: SynapseSpec = SynapseSpec()
    wta_weight_pa: float = Field(-30.0, le=0.0, description="up<->down all-to-all inhibition")
    state_drive: PoissonDrive = PoissonDrive(rate_hz=2000.0, weight_pa=50.0)
    graded_state: GradedStateSpec | None = Field(
        None, description="grade the state drive by the subtract block's output magnitude "
        "(docs/precision.md); None: the paper's fixed rate, only the sign selects the population")
    reward_drive: PoissonDrive = PoissonDrive(rate_hz=300.0, weight_pa=100.0)
    exploration: PoissonDrive = Field(
        PoissonDrive(rate_hz=2000.0, weight_pa=30.0),
        description="motor babbling: per action population a rate redrawn uniformly in "
        "[0, rate_hz] each step",
    )
    subtract: SubtractSpec = SubtractSpec()

    @model_validator(mode="after")
    def _grid(self) -> NetworkSpec:
        # The engine tabulates e^{t/tau} over one cycle: beyond e^700 float64 overflows.
        floor_ms = self.step_ms / 700.0
        for name in ("tau_plus_ms", "tau_minus_ms", "tau_c_ms", "tau_n_ms"):
            value = getattr(self.synapse, name)
            if value < floor_ms:
                raise ValueError(
                    f"synapse.{name} ({value}) must be at least step_ms/700 = {floor_ms:.3g} ms"
                )
        ratio = self.step_ms / self.resolution_ms
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"resolution_ms ({self.resolution_ms}) must divide step_ms ({self.step_ms})"
            )
        d = self.synapse.delay_ms / self.resolution_ms
        if abs(d - round(d)) > 1e-9 or round(d) < 1:
            raise ValueError(
                f"synapse.delay_ms ({self.synapse.delay_ms}) must be a whole number (>= 1) of "
                f"resolution_ms ({self.resolution_ms})"
            )
        return self

    @property
    def substeps_per_step(self) -> int:
        """Integration steps per control cycle."""
        return int(round(self.step_ms / self.resolution_ms))


# ---------------------------------------------------------------------------------------- loop
class LoopSpec(SpecModel):
    """Rules of the closed loop that are not the network's: how a reward is graded and when a
    joint stops learning. Weights trained under one setting are the same network's weights under
    another. Defaults come from ``network.preset`` (``LOOP_PRESETS``)."""

    reward_scale_deg: float | None = Field(
        None, gt=0.0,
        description="graded reward: a rewarded move's dopamine level is min(1, |change of the "
        "joint's distance| / this); None: every rewarded move the full level (binary)",
    )
    rest_after_hold_steps: StepCount | None = Field(
        None, strict=True,
        description="a joint whose own hold count (the reach rules of metrics applied to that "
        "joint's distance alone) reaches this many steps, or whose own reach completes, stops "
        "learning until its run's next target or phase, even if it leaves its target "
        "meanwhile; None: every joint learns throughout",
    )


def _move_loop_keys(data: Any) -> Any:
    """A spec mapping with ``network``'s old loop keys moved to ``loop`` and the preset's loop
    defaults filled in (a value written in the spec wins); a key given in both places is an error
    naming both."""
    if not isinstance(data, dict):
        return data
    net, loop = data.get("network"), data.get("loop")
    if not isinstance(net, dict) or not (loop is None or isinstance(loop, dict)):
        return data
    loop, net = dict(loop or {}), dict(net)
    for key in LOOP_KEYS_ONCE_IN_NETWORK:
        if key in net:
            if key in loop:
                raise ValueError(f"network.{key} and loop.{key} both given; {key} is a loop rule "
                                 f"now: give it once, as loop.{key}")
            loop[key] = net.pop(key)
    preset = net.get("preset", "paper")
    if isinstance(preset, str) and preset in LOOP_PRESETS:
        loop = _deep_merge(LOOP_PRESETS[preset], loop)
    return {**data, "network": net, "loop": loop}


# ------------------------------------------------------------------------------------ schedule
PERTURB_KINDS = ("reverse", "gain", "offset", "noise", "delay", "lock", "link")
# allowed value per kind (inclusive bounds; None: the kind takes no value)
PERTURB_VALUES: dict[str, tuple[float, float] | None] = {
    "reverse": None, "gain": (0.25, 4.0), "offset": (-90.0, 90.0), "noise": (0.0, 30.0),
    "delay": (1, 50), "lock": None, "link": (0.25, 4.0),
}


class PerturbSpec(SpecModel):
    """A change of the arm at the start of a phase (docs/adaptation.md): on the driven joints
    ``joints`` (0-based, as steps.csv's ``joint``), ``reverse`` (commanded move -> -move),
    ``gain`` (value x the commanded move, 0.25-4), ``offset`` (the sensor reads value deg off,
    -90 to 90), ``noise`` (Gaussian sensor noise of value deg SD per cycle, 0-30), ``delay`` (a
    command takes effect value cycles late, 1-50), ``lock`` (the joint does not move) or ``link``
    (the link after the joint, to the next joint or the tool, is value x its length, 0.25-4)."""

    kind: Literal["reverse", "gain", "offset", "noise", "delay", "lock", "link"]
    joints: list[Annotated[int, Field(ge=0, le=CHAIN_MAX_DOF - 1)]] = Field(
        min_length=1, description="driven joints it applies to (0-based)")
    value: float | None = Field(None, description="gain factor, offset or noise SD [deg], delay "
                                "[cycles]; none for reverse and lock")
    scope: Literal["rest", "phase"] = Field(
        "rest", description="rest: from this phase to the end of the schedule; phase: this phase only")

    @field_validator("joints")
    @classmethod
    def _unique_joints(cls, joints: list[int]) -> list[int]:
        if len(set(joints)) != len(joints):
            raise ValueError(f"a joint is given twice: {joints}")
        return joints

    @model_validator(mode="after")
    def _value_fits_kind(self) -> PerturbSpec:
        allowed = PERTURB_VALUES[self.kind]
        if allowed is None:
            if self.value is not None:
                raise ValueError(f"value: {self.kind} takes no value (got {excerpt(self.value)})")
            return self
        lo, hi = allowed
        if self.value is None or not lo <= self.value <= hi:
            raise ValueError(f"value: {self.kind} needs a value in {lo:g}-{hi:g} (got "
                             f"{excerpt(self.value)})")
        if self.kind == "delay" and self.value != int(self.value):
            raise ValueError(f"value: delay is a whole number of cycles (got {self.value:g})")
        return self


class PhaseSpec(SpecModel):
    """One phase of the schedule: a reward function, the goal it is scored by, its length, and
    the changes of the arm that start with it (``perturb``)."""

    reward: Literal["towards", "away", "none"]
    goal: Literal["towards", "away"] | None = Field(
        None, description="reach criterion; default: the reward's, and towards for none"
    )
    targets: TargetCount | None = Field(None, description="length in targets")
    steps: StepCount | None = Field(None, description="length in control steps")
    name: str | None = None
    perturb: list[PerturbSpec] = Field(default_factory=list, description="changes of the arm "
                                       "applied at the phase's start (docs/adaptation.md)")

    @model_serializer(mode="wrap")
    def _drop_no_perturb(self, handler):
        # no perturbation is left out, so specs from before the field dump the same
        data = handler(self)
        if isinstance(data, dict) and not data.get("perturb"):
            data.pop("perturb", None)
        return data

    @model_validator(mode="after")
    def _one_length(self) -> PhaseSpec:
        if (self.targets is None) == (self.steps is None):
            raise ValueError("give exactly one of targets or steps (a positive integer)")
        return self

    @property
    def resolved_goal(self) -> str:
        """The goal the phase is scored by."""
        if self.goal is not None:
            return self.goal
        return "away" if self.reward == "away" else "towards"


class MetricsSpec(SpecModel):
    """The paper's reach rules (section IV-B)."""

    reach_deg: float = Field(5.0, gt=0.0, description="towards: at target when d_total < this")
    away_deg: float = Field(120.0, gt=0.0, description="away: at target when d_total > this")
    hold_steps: StepCount = Field(100, description="steps at target to count as reached")
    miss_reset_steps: StepCount = Field(50, description="consecutive misses that reset the count")
    timeout_steps: StepCount = Field(1000, description="give up on a target after this many")


class RunsSpec(SpecModel):
    """Independent runs (seeds) of the experiment."""

    seeds: list[Annotated[int, Field(ge=0, le=MAX_SEED)]] = Field(
        default_factory=lambda: [0], min_length=1, max_length=MAX_RUNS,
        description="one independent run per seed (unique: a run is a function of spec and seed)")

    @model_validator(mode="after")
    def _unique(self) -> RunsSpec:
        seen = set()
        for s in self.seeds:
            if s in seen:
                raise ValueError(f"seed {s} appears twice; seeds must be unique")
            seen.add(s)
        return self


class EvaluationSpec(SpecModel):
    """How ``dreach evaluate`` (and the evaluation half of ``dreach run``) scores the test targets."""

    learning: Literal["frozen", "online"] = Field(
        "frozen", description="frozen: reward none, weights fixed; online: reward towards"
    )
    targets: TargetCount | None = Field(None, description="first N test targets (default: all; at "
                                        "most the test set's size)")
    baseline: bool = Field(True, description="also score the classical IK controller (controller=ik)")


class SweepSpec(SpecModel):
    """A grid over DoF and the number of initially learned targets (paper Fig. 8)."""

    dof: list[Annotated[int, Field(ge=1, le=CHAIN_MAX_DOF)]] = Field(..., min_length=1, max_length=4096)
    train_targets: list[TargetCount] = Field(..., min_length=1, max_length=1000)
    workers: int = Field(0, ge=0, le=1024, description="local processes, or the workers of a local "
                         "Dask cluster (0: one per core)")
    executor: Literal["local", "dask"] = Field("local", description="where tasks run")
    dask_address: str | None = Field(None, description="dask scheduler (default: a local cluster)")
    seeds_per_task: int = Field(1, ge=1, le=MAX_RUNS, description="seeds of one cell run together "
                                "in one task (the grain; the results are the same for any value)")
    retries: int = Field(2, ge=0, le=100, description="reruns of a task whose worker was lost "
                         "(killed, out of memory) before it is reported failed")
    task_timeout_s: float | None = Field(None, gt=0.0, le=7 * 86400.0, description="a task running "
                                         "longer fails (default: no limit)")
    connect_timeout_s: float = Field(10.0, gt=0.0, le=3600.0, description="wait this long for the "
                                     "dask scheduler")
    no_worker_timeout_s: float = Field(600.0, gt=0.0, le=7 * 86400.0, description="dask: stop (finished "
                                       "tasks kept for --resume) once the scheduler has had no worker "
                                       "for this long")
    keep_weights: bool = Field(False, description="write each cell's trained weights "
                               "(weights/dof{d}_k{k}.npz, all seeds)")


class OutputSpec(SpecModel):
    """Where results go and how much is written."""

    dir: str = "results/default"
    steps_csv: bool = Field(True, description="write steps.csv (one row per step and joint)")
    plots: bool = Field(True, description="write the PNG plots")
    checkpoint_s: float = Field(
        10.0, ge=0.0, le=86400.0,
        description="resume checkpoints: at a target boundary once this many wall seconds have "
        "passed since the last one (0: at every target boundary); always at each stage's end")


RL_KINDS = ("sac", "ppo", "td3")
HyperValue = float | int | str | bool | list[int]


class ControllerSpec(SpecModel):
    """Which controller learns: the paper's spiking networks (``snn``, the default) or a
    stable-baselines3 agent on ``dreach/Reach-v0`` (``sac``, ``ppo``, ``td3``; the ``rl`` extra).
    An agent learns for ``budget_steps`` environment steps on the training split and is scored
    frozen on the test targets; defaults: :data:`dreach.agents.rl.DEFAULTS` (docs/rl.md)."""

    kind: Literal["snn", "sac", "ppo", "td3"] = "snn"
    budget_steps: int = Field(20000, ge=1, le=10**9, description="environment steps to learn for")
    seed: int = Field(0, ge=0, le=2**31 - 1, description="seeds the agent, its envs and torch")
    n_envs: int | None = Field(None, ge=1, le=256, description="arms stepped together while "
                               "learning (default per kind)")
    reward: Literal["towards", "dense"] = Field("dense", description="the env's reward while "
                                                "learning (scoring is by the reach rules)")
    hyper: dict[str, HyperValue] = Field(default_factory=dict, description="the agent's "
                                         "hyper-parameters over the kind's defaults")


class ExperimentSpec(SpecModel):
    """A whole experiment."""

    name: str = "experiment"
    robot: RobotSpec = RobotSpec()
    dataset: DatasetSpec = DatasetSpec()
    network: NetworkSpec = NetworkSpec()
    loop: LoopSpec = LoopSpec()
    schedule: list[PhaseSpec] = Field(
        default_factory=lambda: [PhaseSpec(reward="towards", targets=5)], min_length=1
    )
    metrics: MetricsSpec = MetricsSpec()
    evaluation: EvaluationSpec = EvaluationSpec()
    sweep: SweepSpec | None = None
    runs: RunsSpec = RunsSpec()
    output: OutputSpec = OutputSpec()
    controller: ControllerSpec | None = Field(None, description="None: the spiking networks")

    @model_serializer(mode="wrap")
    def _drop_default_controller(self, handler):
        # no controller section is left out, so specs from before the field dump the same
        data = handler(self)
        if isinstance(data, dict) and data.get("controller") is None:
            data.pop("controller", None)
        return data

    @property
    def learner(self) -> str:
        """The learning controller's kind: snn or an RL agent's."""
        return "snn" if self.controller is None else self.controller.kind

    @model_validator(mode="before")
    @classmethod
    def _loop_rules(cls, data: Any) -> Any:
        if isinstance(data, dict) and "network" not in data:
            data = {**data, "network": {}}
        return _move_loop_keys(data)

    @model_validator(mode="after")
    def _sweep_fits_robot(self) -> ExperimentSpec:
        if self.sweep is not None and self.robot.kind == "ur5" and max(self.sweep.dof) > UR5_DOF:
            raise ValueError(f"sweep.dof {max(self.sweep.dof)} exceeds the ur5's {UR5_DOF} joints")
        return self

    @model_validator(mode="after")
    def _perturbations_fit_arm(self) -> ExperimentSpec:
        dof = self.robot.dof
        for i, phase in enumerate(self.schedule):
            for k, p in enumerate(phase.perturb):
                bad = [j for j in p.joints if j >= dof]
                if bad:
                    raise ValueError(f"schedule[{i}].perturb[{k}].joints: joint {bad[0]} is not "
                                     f"driven; allowed: 0-{dof - 1} (robot.dof {dof}, 0-based)")
        link = next((i for i, p in enumerate(self.schedule) if any(q.kind == "link" for q in p.perturb)),
                    None)
        if link is not None and self.robot.stepping == "dynamic":
            raise ValueError(f"schedule[{link}].perturb: link changes the kinematic model the loop "
                             "scores; pybullet's dynamic arm keeps its lengths (use stepping: kinematic)")
        first = next((i for i, p in enumerate(self.schedule) if p.perturb), None)
        if self.sweep is not None and first is not None:
            raise ValueError(f"schedule[{first}].perturb: not offered in a sweep (run the spec "
                             "with dreach run)")
        if self.learner != "snn" and first is not None:
            raise ValueError(f"schedule[{first}].perturb: not offered for an RL agent's run "
                             f"(controller.kind {self.learner}); drop the controller section")
        return self

    @property
    def perturbed(self) -> bool:
        """Whether any phase of the schedule changes the arm."""
        return any(p.perturb for p in self.schedule)


# ------------------------------------------------------------------------------------- loading
def _format_loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif isinstance(part, str) and part.startswith(("function-", "literal[", "tagged")):
            continue
        else:
            text = str(part)
            out += ("." if out else "") + (text if text.isidentifier() else repr(text))
    return out or "(top level)"


_FIELD_PATH = re.compile(r"[A-Za-z_]\w*(\[\d+\])*(\.[A-Za-z_]\w*(\[\d+\])*)+")


def format_validation_error(source: str, exc: ValidationError, within: tuple[str, ...] = ()) -> str:
    """The first error of ``exc`` as one line: file, field path, value given, what is allowed
    (``within``: the path of the validated section in its file, for a section validated alone)."""
    err = exc.errors(include_url=False)[0]
    path = _format_loc((*within, *err.get("loc", ())))
    msg = err.get("msg", "invalid").replace("Value error, ", "")
    head = msg.split(": ", 1)
    if len(head) == 2 and path.endswith("(top level)") and _FIELD_PATH.fullmatch(head[0]):
        # a check across sections names the field it found wrong: that is the path
        path, msg = head[0], head[1]
    elif len(head) == 2 and head[0] == "value" and ".perturb[" in path:
        path, msg = f"{path}.{head[0]}", head[1]  # a PerturbSpec check naming its field
    if err.get("type") == "extra_forbidden":
        msg = "unknown key (misspelt?)"
    given = err.get("input")
    given_txt = "" if isinstance(given, dict) or err.get("type") == "missing" else \
        f" (got {excerpt(given)})"
    more = len(exc.errors()) - 1
    tail = f" [+{more} more]" if more > 0 else ""
    return " ".join(f"{source}: {path}: {msg}{given_txt}{tail}".splitlines())  # one line, always


def spec_from_dict(data: Any, source: str = "<spec>") -> ExperimentSpec:
    """Validate a parsed YAML mapping; raise SpecError with a one-line message."""
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise SpecError(f"{source}: (top level): expected a mapping of keys, got {type(data).__name__}")
    try:
        return ExperimentSpec.model_validate(data)
    except ValidationError as exc:
        raise SpecError(format_validation_error(source, exc)) from None


MAX_YAML_NODES = 100_000  # a spec has hundreds; an alias bomb of 1 KB expands to billions


class _UniqueKeyLoader(yaml.SafeLoader):
    """YAML SafeLoader that refuses a key given twice in one mapping (instead of the last winning)
    and a document whose aliases expand to more than MAX_YAML_NODES nodes."""

    def construct_document(self, node):
        sizes: dict[int, int] = {}

        def expanded(n) -> int:  # nodes once every alias is copied out (shared nodes counted once each use)
            if id(n) in sizes:
                return sizes[id(n)]
            sizes[id(n)] = 1  # a node that contains itself counts once
            if isinstance(n, yaml.SequenceNode):
                total = 1 + sum(expanded(c) for c in n.value)
            elif isinstance(n, yaml.MappingNode):
                total = 1 + sum(expanded(k) + expanded(v) for k, v in n.value)
            else:
                total = 1
            sizes[id(n)] = min(total, 10 * MAX_YAML_NODES)
            return sizes[id(n)]

        if expanded(node) > MAX_YAML_NODES:
            raise yaml.constructor.ConstructorError(
                None, None, f"aliases expand to more than {MAX_YAML_NODES} values (an alias bomb?)",
                node.start_mark)
        return super().construct_document(node)

    def construct_mapping(self, node, deep=False):
        seen = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                hash(key)
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None, None, "a mapping key must be a plain value", key_node.start_mark) from None
            if key in seen:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r} (first on line {seen[key] + 1})",
                    key_node.start_mark)
            seen[key] = key_node.start_mark.line
        return super().construct_mapping(node, deep=deep)


def parse_yaml(text: str, source: str) -> Any:
    """YAML text -> Python objects, with a one-line SpecError naming the line on any problem."""
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else "?"
        problem = getattr(exc, "problem", None) or "invalid YAML"
        raise SpecError(f"{source}: {where}: {problem}") from None
    except (RecursionError, ValueError, OverflowError) as exc:
        raise SpecError(f"{source}: cannot read the YAML ({type(exc).__name__})") from None


MAX_SPEC_BYTES = 1_000_000


def read_spec_file(path: str | Path) -> ExperimentSpec:
    """Read and validate a YAML spec file (UTF-8 text, not empty, no key given twice)."""
    p = Path(path)
    raw = read_input(p, "spec", MAX_SPEC_BYTES, SpecError)  # a regular file, bounded
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        raise SpecError(f"{p}: not UTF-8 text (a binary file, or another encoding); specs are "
                        "UTF-8 YAML") from None
    if "\x00" in text:
        raise SpecError(f"{p}: holds NUL bytes (a binary file?); specs are UTF-8 YAML")
    data = parse_yaml(text, str(p))
    if data is None:
        raise SpecError(f"{p}: the spec is empty; give at least one key (see experiments/)")
    return spec_from_dict(resolve_input_paths(data, p.parent), str(p))


def load_spec(source: str | Path | dict[str, Any] | ExperimentSpec, *,
              base_dir: str | Path | None = None) -> ExperimentSpec:
    """A validated spec from a YAML file (a ``Path``, or a ``str`` without a newline), YAML text
    (a ``str`` holding a newline), a dict, or an ExperimentSpec (returned as it is).

    Relative dataset and URDF paths are taken from the spec file's folder, or from ``base_dir``
    (default: the working directory) for text and dicts.
    """
    if isinstance(source, ExperimentSpec):
        return source
    if isinstance(source, dict):
        return spec_from_dict(resolve_input_paths(source, Path(base_dir or ".")), "<dict>")
    if isinstance(source, str) and "\n" in source:
        data = parse_yaml(source, "<yaml text>")
        if not isinstance(data, dict):
            raise SpecError("<yaml text>: (top level): expected a mapping of keys")
        return spec_from_dict(resolve_input_paths(data, Path(base_dir or ".")), "<yaml text>")
    if isinstance(source, (str, Path)):
        return read_spec_file(source)
    raise SpecError(f"spec: got {type(source).__name__}; allowed: a path, YAML text, a dict or an "
                    "ExperimentSpec")


def resolve_input_paths(data: Any, base: Path) -> Any:
    """The mapping with its relative input paths (``dataset.train.path``, ``dataset.test.path``,
    ``robot.path``) made absolute from ``base``, the spec file's directory, once: the spec means the
    same files from any working directory (``output.dir`` stays relative to it, as ``--out``)."""
    if not isinstance(data, dict):
        return data
    out = dict(data)

    def fix(section: dict, key: str) -> dict:
        value = section.get(key)
        if isinstance(value, str) and value and not Path(value).is_absolute():
            return {**section, key: os.path.normpath(os.path.join(os.path.abspath(base), value))}
        return section

    if isinstance(out.get("robot"), dict):
        out["robot"] = fix(out["robot"], "path")
    if isinstance(out.get("dataset"), dict):
        ds = dict(out["dataset"])
        for split in ("train", "test"):
            if isinstance(ds.get(split), dict):
                ds[split] = fix(ds[split], "path")
        out["dataset"] = ds
    return out


def resolved_yaml(spec: ExperimentSpec) -> str:
    """The spec with every default filled in, as YAML (stable key order)."""
    return yaml.safe_dump(spec.model_dump(mode="json"), sort_keys=False, default_flow_style=None)

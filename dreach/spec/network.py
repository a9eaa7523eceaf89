"""The ``network`` section (paper section III) and its presets: ``paper`` as printed, ``dreach``
and the graded ones with the departures docs/presets.md measures."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import (
    Field,
    model_validator,
)

from .base import MAX_POPULATION, PositiveMs, SpecModel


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
    fine_range_deg: float | None = Field(
        None, gt=0.0, description="a second subtract block whose interval code spans this range, "
        "the angle taken modulo it (finer steps); near the target (the first block's |delta| "
        "below a quarter of it) the state drive follows this block (docs/precision.md); None: "
        "one block")

    @model_validator(mode="after")
    def _range_ordered(self) -> SubtractSpec:
        if not self.angle_min_deg < self.angle_max_deg:
            raise ValueError("angle_min_deg must be below angle_max_deg")
        if (self.fine_range_deg is not None
                and self.fine_range_deg >= self.angle_max_deg - self.angle_min_deg):
            raise ValueError("fine_range_deg must be below angle_max_deg - angle_min_deg")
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
# graded_precise: graded with a second subtract block on the angle modulo 180 deg (0.18 deg per
# step of its interval code, on graded's 0.1 ms grid), which the drive follows near the target,
# and the lower floor of graded_fine so that the smallest move fits in that step; about graded's
# simulation cost (docs/precision.md).
NETWORK_PRESETS["graded_precise"] = {**NETWORK_PRESETS["graded"], "subtract": {"fine_range_deg": 180.0},
                                     "graded_state": {"full_deg": 30.0, "min_rate_hz": 850.0,
                                                      "exploration": True, "learning_floor": 1.0}}
# A network section without ``preset`` gets the one a user should use, the most precise at about
# graded's cost: graded leaves 0.2-0.7 deg per joint (its interval code's 0.72 deg step), several
# mm on the UR5 (4 own joint targets after 3 training targets: EE median 5.1-6.2 mm over seeds
# 0-2; graded_fine 1.4-2.0 mm at twice the cost; graded_precise 0.7-1.1 mm). The reproduction
# specs (experiments/) name theirs.
DEFAULT_PRESET = "graded_precise"
# The same presets' rules of the closed loop (the ``loop`` section; see the comment above).
LOOP_PRESETS: dict[str, dict[str, Any]] = {
    "paper": {},
    "dreach": {"reward_scale_deg": 3.0, "rest_after_hold_steps": 50},
}
LOOP_PRESETS["graded"] = dict(LOOP_PRESETS["dreach"])
LOOP_PRESETS["graded_fine"] = dict(LOOP_PRESETS["dreach"])
LOOP_PRESETS["graded_precise"] = dict(LOOP_PRESETS["dreach"])
# Keys that sat in ``network`` before the ``loop`` section existed: still read there, and moved.
LOOP_KEYS_ONCE_IN_NETWORK = ("reward_scale_deg", "rest_after_hold_steps")


def deep_merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = deep_merge(out[key], value)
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
    preset: Literal["paper", "dreach", "graded", "graded_fine", "graded_precise"] = Field(
        DEFAULT_PRESET,
        description="parameter preset for every field not given: graded_precise (the default, "
        "the one to use: graded with a second, finer subtract block near the target, the most "
        "precise), graded (dreach with a state drive graded by the subtract block's output "
        "magnitude), graded_fine (graded on a 0.05 ms grid, twice the cost), paper (section III "
        "as printed: the paper's model) or dreach (our tuned departures, which reproduce the "
        "paper's figures), docs/presets.md",
    )

    @model_validator(mode="before")
    @classmethod
    def _apply_preset(cls, data: Any) -> Any:
        if isinstance(data, dict):
            preset = data.get("preset", DEFAULT_PRESET)
            if preset in NETWORK_PRESETS:
                return deep_merge(NETWORK_PRESETS[preset], data)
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



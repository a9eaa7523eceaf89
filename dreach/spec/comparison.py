"""The ``comparison`` section of an ``rl-compare`` spec: the SNN beside RL agents on the same test
targets (:mod:`dreach.agents.rl_compare` runs it; docs/rl.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from ..exceptions import SpecError
from ..files.io import read_input
from .base import CHAIN_MAX_DOF, SpecModel, TargetCount
from .controller import GOAL_KINDS, HyperValue
from .experiment import ExperimentSpec
from .load import format_validation_error, load_spec, parse_yaml, spec_with
from .network import NETWORK_PRESETS

NetworkPreset = Literal[tuple(NETWORK_PRESETS)]  # type: ignore[valid-type]


class AgentPlan(SpecModel):
    """One RL agent of a comparison: learns up to max(budgets) steps, scored at each budget."""

    kind: Literal["sac", "ppo", "td3", "sac_her", "td3_her", "tqc_her", "sac_her_joint",
                  "td3_her_joint", "tqc_her_joint"]
    budgets: list[int] = Field(..., min_length=1, max_length=64)
    n_envs: int | None = Field(None, ge=1, le=256)
    reward: Literal["towards", "dense", "sparse"] | None = None  # None: the kind's default
    hyper: dict[str, HyperValue] = Field(default_factory=dict)
    search_steps: int = Field(0, ge=0, le=6, description="bisection rounds, per seed, between the "
                              "last budget under comparison.goal_reached_pct and the first at or "
                              "over it (0: the budgets only)")
    dof: list[Annotated[int, Field(ge=1, le=CHAIN_MAX_DOF)]] | None = Field(
        None, min_length=1, max_length=64, description="the DoFs of comparison.dof this agent runs at "
        "(None: every one); a kind may appear in several plans at distinct DoFs")
    episode_steps: int | None = Field(None, ge=1, le=10**6, description="controller.episode_steps "
                                      "(goal-conditioned kinds only; None: its default)")
    observe_error: bool | None = Field(None, description="controller.observe_error (plain kinds; "
                                       "None: its default)")

    def controller(self) -> dict:
        """The ``controller`` section this plan sets (budget and seed apart)."""
        out = {"kind": self.kind, "n_envs": self.n_envs, "reward": self.reward, "hyper": self.hyper}
        for key in ("episode_steps", "observe_error"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out

    @field_validator("budgets")
    @classmethod
    def _ascending(cls, v: list[int]) -> list[int]:
        if any(b < 1 or b > 10**9 for b in v) or sorted(set(v)) != v:
            raise ValueError("budgets must be distinct step counts 1-1e9 in ascending order")
        return v


class ComparisonSpec(SpecModel):
    """What ``dreach rl-compare`` runs: the DoFs, the SNN's training-target counts, the agents
    with their step budgets, their seeds, and the share reached whose steps are compared."""

    dof: list[Annotated[int, Field(ge=1, le=CHAIN_MAX_DOF)]] = Field(..., min_length=1, max_length=64)
    snn_train_targets: list[TargetCount] = Field(default_factory=lambda: [1, 3, 10], max_length=64)
    agents: list[AgentPlan] = Field(default_factory=list, max_length=16)
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1, max_length=64,
                             description="the agents' seeds: each agent learns once per seed")
    seed: int | None = Field(None, ge=0, le=2**31 - 1, description="short for seeds: [seed]")
    workers: int = Field(0, ge=0, le=256, description="processes training agents at once (0: one "
                         "per core; 1: in this process)")
    baseline: bool = Field(True, description="score the IK controller too")
    goal_reached_pct: float = Field(95.0, gt=0.0, le=100.0, description="the share reached whose "
                                    "environment steps the ratio compares")
    snn_presets: list[NetworkPreset] | None = Field(
        None, min_length=1, max_length=8, description="the SNN once per network preset (controller "
        "snn_<preset>; the spec's network section may then name only its preset); None: the spec's "
        "network, controller snn")

    @field_validator("snn_presets")
    @classmethod
    def _distinct_presets(cls, v: list[str] | None) -> list[str] | None:
        if v is not None and len(set(v)) != len(v):
            raise ValueError("snn_presets must be distinct presets")
        return v

    def plans_at(self, dof: int) -> list[AgentPlan]:
        """The agent plans that run at ``dof``."""
        return [p for p in self.agents if p.dof is None or dof in p.dof]

    @field_validator("seeds")
    @classmethod
    def _distinct_seeds(cls, v: list[int]) -> list[int]:
        if any(s < 0 or s > 2**31 - 1 for s in v) or len(set(v)) != len(v):
            raise ValueError("seeds must be distinct integers 0-2147483647")
        return v

    @model_validator(mode="after")
    def _seed_is_short_for_seeds(self) -> ComparisonSpec:
        if self.seed is None:
            return self
        if "seeds" in self.model_fields_set:
            raise ValueError("seed: given beside seeds; give one (seed: N is short for seeds: [N])")
        return self.model_copy(update={"seeds": [self.seed], "seed": None})

    def sha_json(self) -> str:
        """The fields that decide the rows (not ``workers``; ``seed`` is folded into ``seeds``)."""
        return self.model_dump_json(exclude={"seed", "workers"})


def load_comparison(path: str | Path) -> tuple[ExperimentSpec, ComparisonSpec]:
    """The experiment spec and its ``comparison`` section from a YAML file (one-line SpecError
    naming the field for bad input)."""
    path = Path(path)
    data = parse_yaml(read_input(path, "spec", 1 << 20, SpecError).decode("utf-8", "replace"), str(path))
    if not isinstance(data, dict):
        raise SpecError(f"{path}: (top level): expected a mapping of keys")
    if "comparison" not in data:
        raise SpecError(f"{path}: comparison: missing; rl-compare needs a comparison section "
                        "(dof, snn_train_targets, agents)")
    data = dict(data)
    raw = data.pop("comparison")
    try:
        comp = ComparisonSpec.model_validate(raw)
    except ValidationError as exc:
        raise SpecError(format_validation_error(str(path), exc, ("comparison",))) from None
    _check_plans(path, comp)
    spec = load_spec(data, base_dir=path.parent)
    try:
        snn_specs(spec, comp)
    except SpecError as exc:
        raise SpecError(f"{path}: {exc}") from None
    if spec.robot.kind == "ur5" and max(comp.dof) > 6:
        raise SpecError(f"{path}: comparison.dof: {max(comp.dof)} exceeds the ur5's 6 joints")
    for i, dof in enumerate(comp.dof):  # each DoF a spec of its own: its errors name this field
        try:
            spec_with(spec, robot={"dof": int(dof)})
        except SpecError as exc:
            why = str(exc).split(": ", 1)[1] if str(exc).startswith("<dict>: ") else str(exc)
            raise SpecError(f"{path}: comparison.dof[{i}]: {dof}: {why}") from None
    return spec, comp


def _check_plans(path: Path, comp: ComparisonSpec) -> None:
    """Each plan's DoFs among comparison.dof, one plan per kind and DoF (the cells' names), and
    ``episode_steps`` only where it is used (a goal-conditioned kind's training episodes)."""
    seen: set[tuple[str, int]] = set()
    for i, plan in enumerate(comp.agents):
        if plan.episode_steps is not None and plan.kind not in GOAL_KINDS:
            raise SpecError(f"{path}: comparison.agents[{i}].episode_steps: {plan.episode_steps} for "
                            f"{plan.kind}, which does not use it (its episode is a target, ended by the "
                            f"reach rules); allowed: only with a goal-conditioned kind ({', '.join(GOAL_KINDS)})")
        dofs = plan.dof if plan.dof is not None else comp.dof
        extra = sorted(set(dofs) - set(comp.dof))
        if extra:
            raise SpecError(f"{path}: comparison.agents[{i}].dof: {extra} not in comparison.dof {comp.dof}")
        twice = sorted(d for d in dofs if (plan.kind, d) in seen)
        if twice:
            raise SpecError(f"{path}: comparison.agents[{i}]: {plan.kind} at {twice} DoF twice; allowed: "
                            "one plan per kind and DoF")
        seen.update((plan.kind, d) for d in dofs)


def snn_specs(spec: ExperimentSpec, comp: ComparisonSpec) -> dict[str, ExperimentSpec]:
    """The SNN's controller label -> its spec: ``{"snn": spec}``, or with ``comp.snn_presets`` one
    spec per preset (``snn_<preset>``), each the spec with that preset's network and loop. A
    network or loop section setting more than its preset is refused then (a field set for one
    preset is not one to carry into another)."""
    if comp.snn_presets is None:
        return {"snn": spec}
    data = spec.model_dump(mode="json")
    data.pop("loop", None)
    bare = load_spec({**data, "network": {"preset": spec.network.preset}})
    for section in ("network", "loop"):
        if getattr(bare, section) != getattr(spec, section):
            raise SpecError(f"comparison.snn_presets: the spec's {section} section sets fields beyond "
                            f"its preset; allowed with snn_presets: network: {{preset: NAME}} and no "
                            f"{section} fields (one spec per network otherwise)")
    return {f"snn_{p}": load_spec({**data, "network": {"preset": p}}) for p in comp.snn_presets}

"""The ``comparison`` section of an ``rl-compare`` spec: the SNN beside RL agents on the same test
targets (:mod:`dreach.agents.rl_compare` runs it; docs/rl.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, ValidationError, field_validator, model_validator

from ..exceptions import SpecError
from ..files.io import read_input
from .base import CHAIN_MAX_DOF, SpecModel, TargetCount
from .controller import HyperValue
from .experiment import ExperimentSpec
from .load import format_validation_error, load_spec, parse_yaml, spec_with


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
            raise ValueError("seed and seeds both given; give one (seed: N is short for seeds: [N])")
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
    spec = load_spec(data, base_dir=path.parent)
    if spec.robot.kind == "ur5" and max(comp.dof) > 6:
        raise SpecError(f"{path}: comparison.dof: {max(comp.dof)} exceeds the ur5's 6 joints")
    for i, dof in enumerate(comp.dof):  # each DoF a spec of its own: its errors name this field
        try:
            spec_with(spec, robot={"dof": int(dof)})
        except SpecError as exc:
            why = str(exc).split(": ", 1)[1] if str(exc).startswith("<dict>: ") else str(exc)
            raise SpecError(f"{path}: comparison.dof[{i}]: {dof}: {why}") from None
    return spec, comp

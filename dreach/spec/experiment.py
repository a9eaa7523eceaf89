"""The whole spec: every section nested into one :class:`ExperimentSpec`."""

from __future__ import annotations

from contextvars import ContextVar
from typing import Any

from pydantic import (
    BaseModel,
    Field,
    ValidationError,
    model_serializer,
    model_validator,
)

from ..exceptions import SpecError
from ..files.cache import SPLIT_N, SPLIT_SEEDS, default_dataset_path, robot_key
from .agents import AgentSpec
from .base import UR5_DOF, SpecModel, format_validation_error
from .controller import ControllerSpec
from .dataset import DatasetSpec
from .evaluation import EvaluationSpec, MetricsSpec
from .loop import LoopSpec, move_loop_keys
from .network import NetworkSpec
from .output import OutputSpec
from .robot import RobotSpec
from .runs import RunsSpec, SweepSpec
from .schedule import PhaseSpec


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
    agents: list[AgentSpec] = Field(default_factory=list, description="RL agents beside the "
                                    "network through a schedule that changes the arm "
                                    "(docs/adaptation.md)")

    @model_serializer(mode="wrap")
    def _drop_default_controller(self, handler):
        # no controller section (no agents) is left out, so specs from before the field dump the same
        data = handler(self)
        if isinstance(data, dict) and data.get("controller") is None:
            data.pop("controller", None)
        if isinstance(data, dict) and not data.get("agents"):
            data.pop("agents", None)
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
        return move_loop_keys(_default_datasets(data))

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

    @model_validator(mode="after")
    def _agents_fit(self) -> ExperimentSpec:
        if not self.agents:
            return self
        if self.learner != "snn":
            raise ValueError(f"agents: beside the spiking networks only (controller.kind "
                             f"{self.learner}); drop the agents or the controller section")
        if not self.perturbed:
            raise ValueError("agents: offered beside a schedule that changes the arm (a phase "
                             "with perturb); allowed: none without one")
        kinds = [a.kind for a in self.agents]
        twice = next((k for k in kinds if kinds.count(k) > 1), None)
        if twice is not None:
            raise ValueError(f"agents: kind {twice} is given twice; allowed: each kind once (give "
                             "it several seeds)")
        for i, agent in enumerate(self.agents):
            seeds = self.agent_seeds(agent)
            other = [s for s in seeds if s not in self.runs.seeds]
            if other:
                raise ValueError(f"agents[{i}].seeds: {other[0]} is not a run seed; allowed: "
                                 f"seeds of runs.seeds ({', '.join(map(str, self.runs.seeds))}), "
                                 "whose rows the agent's sit beside")
            big = [s for s in seeds if s > 2**31 - 1]
            if big:
                raise ValueError(f"agents[{i}].seeds: {big[0]}; an agent's seed is 0-2147483647 "
                                 "(give seeds)")
        return self

    def agent_seeds(self, agent: AgentSpec) -> list[int]:
        """The seeds an agent runs with: its own, else ``runs.seeds``."""
        return list(agent.seeds) if agent.seeds is not None else list(self.runs.seeds)

    @property
    def perturbed(self) -> bool:
        """Whether any phase of the schedule changes the arm."""
        return any(p.perturb for p in self.schedule)

    def __init__(self, **data: Any) -> None:
        # built in code (ExperimentSpec(robot=...)) or read (spec_from_dict, which names the
        # source): the one-line SpecError, never pydantic's many-line ValidationError
        try:
            super().__init__(**data)
        except ValidationError as exc:
            raise SpecError(format_validation_error(SPEC_SOURCE.get(), exc)) from None


# the source a spec is being read from (spec_from_dict sets it): named by ExperimentSpec's errors
SPEC_SOURCE: ContextVar[str] = ContextVar("spec_source", default="ExperimentSpec")


def _default_datasets(data: Any) -> Any:
    """A spec mapping whose missing dataset splits are its robot's default datasets
    (:mod:`dreach.files.cache`: the committed ones, else a per-user cache file; never the working
    directory)."""
    if not isinstance(data, dict):
        return data
    ds = data.get("dataset", {})
    if not isinstance(ds, dict) or ("train" in ds and "test" in ds):
        return data
    robot = data.get("robot", {})
    robot = robot.model_dump() if isinstance(robot, BaseModel) else robot
    if not isinstance(robot, dict):
        return data
    generation = {k: v for k, v in ds.items() if k not in ("train", "test")} or None
    key = robot_key(robot)
    ds = dict(ds)
    for split in ("train", "test"):
        if split not in ds:
            ds[split] = {"n": SPLIT_N, "seed": SPLIT_SEEDS[split],
                         "path": default_dataset_path(key, split, generation)}
    return {**data, "dataset": ds}



"""Experiment specs: one pydantic schema for everything an experiment needs, read from YAML.

Every model forbids unknown keys and is frozen. Field names carry their units (``_ms``, ``_pa``,
``_pf``, ``_mv``, ``_deg``, ``_m``, ``_rad``, ``_hz``). Defaults are the paper's values
(section III for the network, section IV-B for the metrics) unless a field's description says
otherwise. ``load_spec`` turns every problem into a one-line :class:`SpecError` naming the file,
the field's path in the YAML, the value given and what is allowed.

One module per section of the YAML (robot, dataset, network and its presets, loop, schedule,
metrics and evaluation, runs and sweep, output, controller, and the RL comparison), nested into
:class:`ExperimentSpec` (experiment); reading and writing YAML is :mod:`.load`. The models and
functions callers use are re-exported here: ``from dreach.spec import ExperimentSpec``.
"""

from __future__ import annotations

from .agents import AGENT_MODES, AgentSpec
from .base import CHAIN_MAX_DOF, MAX_POPULATION, MAX_RUNS, MAX_SEED, MAX_STEPS, MAX_TARGETS, UR5_DOF, SpecModel
from .comparison import AgentPlan, ComparisonSpec, load_comparison
from .controller import GOAL_KINDS, HER_KINDS, JOINT_KINDS, RL_KINDS, ControllerSpec, HyperValue
from .dataset import DatasetSpec, DatasetSplitSpec, IKSpec
from .evaluation import EvaluationSpec, MetricsSpec
from .experiment import ExperimentSpec
from .load import (
    MAX_SPEC_BYTES,
    format_validation_error,
    load_spec,
    parse_yaml,
    read_spec_file,
    resolve_input_paths,
    resolved_yaml,
    spec_from_dict,
    spec_with,
)
from .loop import LoopSpec
from .network import (
    DEFAULT_PRESET,
    LOOP_PRESETS,
    NETWORK_PRESETS,
    GradedStateSpec,
    NetworkSpec,
    NeuronSpec,
    PoissonDrive,
    PopulationSizes,
    SubtractSpec,
    SynapseSpec,
)
from .output import OutputSpec
from .robot import RobotSpec
from .runs import RunsSpec, SweepSpec
from .schedule import PERTURB_KINDS, PERTURB_VALUES, PerturbSpec, PhaseSpec

__all__ = [
    "CHAIN_MAX_DOF", "MAX_POPULATION", "MAX_RUNS", "MAX_SEED", "MAX_STEPS", "MAX_TARGETS", "UR5_DOF",
    "SpecModel", "AGENT_MODES", "AgentSpec",
    "RL_KINDS", "GOAL_KINDS", "HER_KINDS", "JOINT_KINDS", "ControllerSpec", "HyperValue",
    "DatasetSpec", "DatasetSplitSpec", "IKSpec",
    "EvaluationSpec", "MetricsSpec", "ExperimentSpec", "MAX_SPEC_BYTES", "format_validation_error",
    "load_spec", "parse_yaml", "read_spec_file", "resolve_input_paths", "resolved_yaml", "spec_from_dict", "spec_with",
    "LoopSpec", "DEFAULT_PRESET", "LOOP_PRESETS", "NETWORK_PRESETS", "GradedStateSpec", "NetworkSpec", "NeuronSpec",
    "PoissonDrive", "PopulationSizes", "SubtractSpec", "SynapseSpec", "OutputSpec", "RobotSpec",
    "RunsSpec", "SweepSpec", "PhaseSpec", "PERTURB_KINDS", "PERTURB_VALUES", "PerturbSpec",
    "AgentPlan", "ComparisonSpec", "load_comparison",
]

"""dreach: spiking networks that learn, by dopamine-modulated STDP, to drive a robot arm to its targets.

The public API, flat (``import dreach; dreach.run(...)``); the names load on first use, so the
command line starts fast:

- specs: :func:`load_spec` (a file, YAML text, a dict), :class:`ExperimentSpec`
- commands: :func:`train`, :func:`evaluate`, :func:`run` (an output dir optional)
- a trained network: :func:`load_weights`, :class:`SNNPolicy`
- the loop: :class:`ReachLoop`, :func:`closed_loop`, :class:`TargetSet`
- robots and IK: :func:`robots`, :func:`robot`, :func:`solve_position`, :func:`solve_ik`,
  :func:`fk_world`
- Gymnasium: ``import dreach.envs`` registers ``dreach/Reach-v0`` (:class:`ReachEnv`,
  :class:`ReachVectorEnv`)
- errors: :class:`DreachError` and its subclasses
"""

from __future__ import annotations

import importlib
import sys
from typing import TYPE_CHECKING

from .exceptions import (
    DatasetError,
    DreachError,
    GoalError,
    IKDidNotConverge,
    OutputError,
    RobotError,
    SpecError,
    WeightsError,
)

__version__ = "0.1.0"

_LAZY = {
    "load_spec": "spec", "train": "api", "evaluate": "api", "run": "api", "robots": "urdf.describe",
    "robot": "urdf.describe", "solve_position": "arms.ik", "solve_ik": "arms.ik", "fk_world": "arms.ik",
    "ExperimentSpec": "spec", "load_weights": "loop.policy", "SNNPolicy": "loop.policy",
    "Weights": "loop.policy", "ReachLoop": "loop", "closed_loop": "loop",
    "TargetSet": "arms.ik.targets", "ReachEnv": "envs", "ReachVectorEnv": "envs",
    "ExperimentResult": "runs.experiment",
}

__all__ = [
    "DatasetError", "DreachError", "ExperimentResult", "ExperimentSpec", "GoalError",
    "IKDidNotConverge",
    "OutputError", "ReachEnv", "ReachLoop", "ReachVectorEnv", "RobotError", "SNNPolicy",
    "SpecError", "TargetSet", "Weights", "WeightsError", "__version__", "closed_loop", "evaluate",
    "fk_world", "load_spec", "load_weights", "robot", "robots", "run", "solve_ik", "solve_position",
    "train",
]

if TYPE_CHECKING:
    from .api import evaluate, run, train
    from .arms.ik import fk_world, solve_ik, solve_position
    from .arms.ik.targets import TargetSet
    from .envs import ReachEnv, ReachVectorEnv
    from .loop import ReachLoop, closed_loop
    from .loop.policy import SNNPolicy, Weights, load_weights
    from .runs.experiment import ExperimentResult
    from .spec import ExperimentSpec, load_spec
    from .urdf.describe import robot, robots


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'dreach' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)


if "gymnasium" in sys.modules:  # Gymnasium already loaded: dreach/Reach-v0 costs nothing more
    importlib.import_module(".envs", __name__).register()

"""The public Python API behind ``import dreach``: specs from anything, the three commands with
an optional output dir, and the robots' names.

Every function raises :class:`~dreach.exceptions.DreachError` subclasses with the CLI's one-line
messages. With ``out_dir=None`` nothing is written: the rows come back as DataFrames (the values
the CSV files of a run into a dir hold) and the trained weights as arrays.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from .exceptions import SpecError
from .spec import ExperimentSpec, parse_yaml, resolve_input_paths, spec_from_dict
from .spec import load_spec as _load_spec_file

__all__ = ["evaluate", "load_spec", "robot", "robots", "run", "train"]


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
        return _load_spec_file(source)
    raise SpecError(f"spec: got {type(source).__name__}; allowed: a path, YAML text, a dict or an "
                    "ExperimentSpec")


def train(spec, out_dir: str | Path | None = None, *, make_datasets: bool = False,
          show_progress: bool = False, **opts):
    """Learn on the training targets with the spec's schedule.

    Returns an :class:`~dreach.runs.experiment.ExperimentResult`: ``targets`` and ``summary``
    DataFrames, ``steps`` (in memory) and ``weights`` (in memory; with ``out_dir`` they are in
    ``out_dir/weights.npz``). ``opts``: ``resume``, ``overwrite`` (with an ``out_dir``).
    """
    # deferred: experiment loads numba, pandas and the engine; `dreach.load_spec` (this module) stays light
    from .runs import experiment

    return experiment.train(load_spec(spec), _dir(out_dir), show_progress=show_progress,
                            make_datasets=make_datasets, **opts)


def evaluate(spec, weights, out_dir: str | Path | None = None, *, learning: str | None = None,
             make_datasets: bool = False, show_progress: bool = False, **opts):
    """Score the test targets (learning frozen unless ``learning="online"``) from ``weights``:
    a ``weights.npz`` path, or the ``weights`` of an earlier result."""
    # deferred: experiment loads numba, pandas and the engine; `dreach.load_spec` (this module) stays light
    from .runs import experiment

    w = weights if isinstance(weights, dict) else Path(weights)
    return experiment.evaluate(load_spec(spec), w, _dir(out_dir), learning=learning,
                               show_progress=show_progress, make_datasets=make_datasets, **opts)


def run(spec, out_dir: str | Path | None = None, *, make_datasets: bool = False,
        show_progress: bool = False, **opts):
    """Train, then evaluate every seed beside the IK baseline (``dreach run`` without a sweep)."""
    # deferred: experiment loads numba, pandas and the engine; `dreach.load_spec` (this module) stays light
    from .runs import experiment

    return experiment.run(load_spec(spec), _dir(out_dir), show_progress=show_progress,
                          make_datasets=make_datasets, **opts)


def robots() -> list[str]:
    """The built-in arms' names (``robot: {kind: urdf, name: NAME}``, or ``kind: ur5``); a
    generated serial chain is ``kind: chain``."""
    # deferred: robots loads numpy and numba, which `dreach.load_spec` (this module) does not need
    from .arms.describe import BUILTIN

    return list(BUILTIN)


def robot(name: str):
    """A built-in arm's description (:class:`dreach.arms.describe.Robot`): ``urdf_path`` (a loadable URDF,
    meshes resolved), ``joint_names``, ``lower_deg`` / ``upper_deg``, ``speed_limit_deg_s``,
    ``home_deg``, ``tool_link``; ``chainN`` for an N-joint generated chain."""
    # deferred: robots loads numpy and numba, which `dreach.load_spec` (this module) does not need
    from .arms.describe import builtin_robot, chain_robot

    if isinstance(name, str) and name.startswith("chain") and name[5:].isdigit():
        return chain_robot(int(name[5:]))
    return builtin_robot(name)


def _dir(out_dir: str | Path | None) -> Path | None:
    if out_dir is None:
        return None
    if str(out_dir) == "":
        raise SpecError("out_dir: empty; allowed: a directory path, or None to write nothing")
    return Path(out_dir)

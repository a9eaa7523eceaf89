"""The public Python API behind ``import dreach``: specs from anything, the three commands with
an optional output dir, and the robots' names.

Every function raises :class:`~dreach.exceptions.DreachError` subclasses with the CLI's one-line
messages. With ``out_dir=None`` nothing is written: the rows come back as DataFrames (the values
the CSV files of a run into a dir hold) and the trained weights as arrays.
"""

from __future__ import annotations

from pathlib import Path

from .agents import rl
from .exceptions import SpecError
from .runs import experiment
from .spec import ExperimentSpec, load_spec
from .urdf.describe import robot, robots

__all__ = ["evaluate", "load_spec", "robot", "robots", "run", "train"]


def train(spec, out_dir: str | Path | None = None, *, make_datasets: bool = False,
          show_progress: bool = False, **opts):
    """Learn on the training targets with the spec's schedule.

    Returns an :class:`~dreach.runs.experiment.ExperimentResult`: ``targets`` and ``summary``
    DataFrames, ``steps`` (in memory) and ``weights`` (in memory; with ``out_dir`` they are in
    ``out_dir/weights.npz``). ``opts``: ``resume``, ``overwrite`` (with an ``out_dir``).
    """
    return command(load_spec(spec), "train", _dir(out_dir), show_progress=show_progress,
                   make_datasets=make_datasets, **opts)


def evaluate(spec, weights, out_dir: str | Path | None = None, *, learning: str | None = None,
             make_datasets: bool = False, show_progress: bool = False, **opts):
    """Score the test targets (learning frozen unless ``learning="online"``) from ``weights``:
    a ``weights.npz`` path, or the ``weights`` of an earlier result."""
    w = weights if isinstance(weights, dict) else Path(weights)
    return command(load_spec(spec), "evaluate", _dir(out_dir), weights=w, learning=learning,
                   show_progress=show_progress, make_datasets=make_datasets, **opts)


def run(spec, out_dir: str | Path | None = None, *, make_datasets: bool = False,
        show_progress: bool = False, **opts):
    """Train, then evaluate every seed beside the IK baseline (``dreach run`` without a sweep)."""
    return command(load_spec(spec), "run", _dir(out_dir), show_progress=show_progress,
                   make_datasets=make_datasets, **opts)


def command(spec: ExperimentSpec, name: str, out_dir: Path | None, *, realtime: bool = False,
            show_progress: bool = False, **opts):
    """``train``, ``evaluate`` or ``run`` of a loaded spec: a spec whose ``controller.kind`` names
    an RL agent goes to :func:`dreach.agents.rl.execute`, every other to the spiking networks'
    :func:`dreach.runs.experiment.execute` (the one place the two meet)."""
    if spec.learner != "snn":
        if realtime:
            raise SpecError(f"controller.kind: {spec.learner}: --realtime paces the spiking "
                            "networks' cycles; an RL agent's run is not paced (drop --realtime)")
        return rl.execute(spec, out_dir, name, **opts)
    return experiment.execute(spec, out_dir, name, show_progress=show_progress, realtime=realtime,
                              **opts)


def _dir(out_dir: str | Path | None) -> Path | None:
    if out_dir is None:
        return None
    if str(out_dir) == "":
        raise SpecError("out_dir: empty; allowed: a directory path, or None to write nothing")
    return Path(out_dir)

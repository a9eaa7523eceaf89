"""The public Python API behind ``import dreach``: specs from anything, the three commands with
an optional output dir, and the robots' names.

Every function raises :class:`~dreach.exceptions.DreachError` subclasses with the CLI's one-line
messages. With ``out_dir=None`` nothing is written: the rows come back as DataFrames (the values
the CSV files of a run into a dir hold) and the trained weights as arrays.
"""

from __future__ import annotations

import re
from pathlib import Path

from .agents import online, rl
from .exceptions import DreachError, SpecError, WeightsError
from .files.io import excerpt
from .runs import experiment
from .spec import ExperimentSpec, load_spec
from .spec.load import source_name
from .urdf.describe import robot, robots

__all__ = ["evaluate", "load_spec", "robot", "robots", "run", "train"]


def train(spec, out_dir: str | Path | None = None, *, make_datasets: bool = False,
          show_progress: bool = False, targets=None, **opts):
    """Learn on the training targets with the spec's schedule (``targets``: a
    :class:`~dreach.TargetSet` of one's own instead of the train split).

    Returns an :class:`~dreach.runs.experiment.ExperimentResult`: ``targets`` and ``summary``
    DataFrames, ``steps`` (in memory) and ``weights`` (in memory; with ``out_dir`` they are in
    ``out_dir/weights.npz``). ``opts``: ``resume``, ``overwrite`` (with an ``out_dir``).
    """
    return _in_python(load_spec(spec), "train", _dir(out_dir), source=source_name(spec),
                      show_progress=show_progress, make_datasets=make_datasets, targets=targets,
                      **_opts(opts, make_datasets=make_datasets, show_progress=show_progress))


def evaluate(spec, weights, out_dir: str | Path | None = None, *, learning: str | None = None,
             make_datasets: bool = False, show_progress: bool = False, targets=None, **opts):
    """Score the test targets (learning frozen unless ``learning="online"``) from ``weights``:
    a ``weights.npz`` path, or the ``weights`` of an earlier result. ``targets``: a
    :class:`~dreach.TargetSet` of one's own to score instead (every one of them)."""
    if learning is not None and (not isinstance(learning, str) or learning not in ("frozen", "online")):
        raise SpecError(f"learning: got {_shown(learning)}; allowed: None (the spec's "
                        "evaluation.learning), 'frozen', 'online'")
    if isinstance(weights, dict):
        w = weights
    elif isinstance(weights, (str, Path)) and str(weights):
        w = Path(weights)
    else:
        raise WeightsError(f"weights: got {_shown(weights)}; allowed: a weights.npz path or the "
                           "weights of a result (result.weights)")
    return _in_python(load_spec(spec), "evaluate", _dir(out_dir), source=source_name(spec),
                      weights=w, learning=learning, show_progress=show_progress,
                      make_datasets=make_datasets, targets=targets,
                      **_opts(opts, make_datasets=make_datasets, show_progress=show_progress))


def run(spec, out_dir: str | Path | None = None, *, make_datasets: bool = False,
        show_progress: bool = False, targets=None, **opts):
    """Train, then evaluate every seed beside the IK baseline (``dreach run`` without a sweep);
    ``targets``: own test targets (a :class:`~dreach.TargetSet`), or a dict of own ``train``
    and/or ``test`` targets."""
    return _in_python(load_spec(spec), "run", _dir(out_dir), source=source_name(spec),
                      show_progress=show_progress, make_datasets=make_datasets, targets=targets,
                      **_opts(opts, make_datasets=make_datasets, show_progress=show_progress))


OPTIONS = ("resume", "overwrite", "realtime")


def _opts(opts: dict, **flags) -> dict:
    """The commands' keyword options, checked (an unknown name is a SpecError, not a TypeError;
    a flag is True or False, not a value that happens to be truthy)."""
    bad = [k for k in opts if k not in OPTIONS]
    if bad:
        raise SpecError(f"{bad[0]}: not an option; allowed: {', '.join(OPTIONS)}, make_datasets, "
                        "show_progress, targets")
    for name, value in {**opts, **flags}.items():
        if not isinstance(value, bool):
            raise SpecError(f"{name}: got {_shown(value)}; allowed: True or False")
    return opts


def command(spec: ExperimentSpec, name: str, out_dir: Path | None, *, source: str | None = None,
            realtime: bool = False, show_progress: bool = False, targets=None, **opts):
    """``train``, ``evaluate`` or ``run`` of a loaded spec: a spec whose ``controller.kind`` names
    an RL agent goes to :func:`dreach.agents.rl.execute`, every other to the spiking networks'
    :func:`dreach.runs.experiment.execute` (the one place the two meet). ``source``: what the
    spec was read from (its file), named first by the agents' errors, as by the spec's own
    (default: as :func:`~dreach.spec.load.source_name` names a spec built in code)."""
    return _command(spec, name, out_dir, source=source or source_name(spec), realtime=realtime,
                    show_progress=show_progress, targets=targets, **opts)


def _in_python(spec: ExperimentSpec, name: str, out_dir: Path | None, **kw):
    """:func:`command` for the Python API: its messages name the CLI's flags (``--resume``,
    ``--overwrite``, ...), which here are arguments (``resume=True``, ...)."""
    try:
        return command(spec, name, out_dir, **kw)
    except DreachError as exc:
        text = python_terms(str(exc))
        if text == str(exc):
            raise
        try:
            new = type(exc)(text)
        except TypeError:
            raise exc from None
        raise new from None


# the CLI's flags as the Python API's arguments, for messages shared by both
_FLAG_WORDS = {"--resume": "resume=True", "--overwrite": "overwrite=True",
               "--make-datasets": "make_datasets=True", "--realtime": "realtime=True",
               "--out": "out_dir"}


def python_terms(message: str) -> str:
    """``message`` with the CLI's flags (``--resume``, ``--overwrite``, ...) named as the Python
    API's arguments."""
    return re.sub(r"--(resume|overwrite|make-datasets|realtime|out)\b(?!-)",
                  lambda m: _FLAG_WORDS[m.group(0)], message)


def _command(spec: ExperimentSpec, name: str, out_dir: Path | None, *, source: str,
             realtime: bool = False, show_progress: bool = False, targets=None, **opts):
    if spec.learner != "snn":
        if realtime:
            raise SpecError(f"controller.kind: {spec.learner}: --realtime paces the spiking "
                            "networks' cycles; an RL agent's run is not paced (drop --realtime)")
        if targets is not None:
            raise SpecError(f"targets: own targets drive the spiking networks; controller.kind "
                            f"{spec.learner} reads the spec's datasets")
        online.check_spec_agents(spec, source)  # before anything is written
        return rl.execute(spec, out_dir, name, **opts)
    extra = None
    if spec.agents and name == "run":  # RL agents beside the network through the changed arm
        online.check_spec_agents(spec, source)  # before anything is written
        extra = online.agent_stages(spec)
    return experiment.execute(spec, out_dir, name, show_progress=show_progress, realtime=realtime,
                              targets=targets, extra_stages=extra, **opts)


def _dir(out_dir: str | Path | None) -> Path | None:
    if out_dir is None:
        return None
    if not isinstance(out_dir, (str, Path)):
        raise SpecError(f"out_dir: got {_shown(out_dir)}; allowed: a directory path, or None to "
                        "write nothing")
    if str(out_dir) == "":
        raise SpecError("out_dir: empty; allowed: a directory path, or None to write nothing")
    return Path(out_dir)


def _shown(value) -> str:
    """A value as a one-line message may show it: a short repr of a scalar, else its type."""
    if value is None or isinstance(value, (str, bytes, int, float)):
        return excerpt(value)
    return type(value).__name__

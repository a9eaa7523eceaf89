"""What a run is built from: its targets, arms and networks, and the weights they hold.

The builders every command, the library, the Gymnasium env and the benchmarks share; each raises a
one-line :class:`~dreach.exceptions.DreachError` naming the file or field when an input does not fit.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..arms.ik.datafile import load_dataset, sidecar_path
from ..arms.ik.dataset import generate_spec_datasets
from ..arms.ik.targets import TargetSet
from ..arms.sim.arm import Arm
from ..exceptions import DatasetError, SpecError, WeightsError
from ..files.io import read_npz, write_npz_atomic
from ..snn.batch import RunNetworks
from ..snn.checkpoint import check_checkpoint, check_weight_values
from ..snn.memory import check_network_memory
from ..snn.nest_backend import NestJointNetworks
from ..spec import ExperimentSpec


def input_files(spec: ExperimentSpec) -> tuple[str, ...]:
    """Every file a run of ``spec`` reads: the datasets, their sidecars and a user's URDF (what
    no output of the run may land on)."""
    paths = [spec.dataset.train.path, spec.dataset.test.path]
    paths += [str(sidecar_path(p)) for p in list(paths)]
    if spec.robot.path:
        paths.append(spec.robot.path)
    return tuple(paths)


def load_targets(spec: ExperimentSpec, split: str, limit: int | None = None,
                 make_datasets: bool = False) -> TargetSet:
    """The train or test targets of a spec; a missing CSV is an error unless ``make_datasets``."""
    path = Path(getattr(spec.dataset, split).path)
    if not path.exists():
        if not make_datasets:
            raise DatasetError(f"{path}: dataset.{split}.path: file not found; make it with "
                               "`dreach gen-dataset --spec SPEC` (or pass --make-datasets)")
        generate_spec_datasets(spec, only_missing=True)
    frame = load_dataset(path, spec.robot.n_joints, robot=spec.robot)
    if len(frame) == 0:
        raise DatasetError(f"{path}: the dataset holds no targets")
    if limit is not None and limit > len(frame):
        raise SpecError(f"evaluation.targets: {limit} exceeds the {len(frame)} targets of {path}; "
                        f"allowed: 1-{len(frame)}")
    return TargetSet.from_frame(frame, spec.robot.n_joints, limit)


def command_targets(spec: ExperimentSpec, command: str, make_datasets: bool = False,
                    skip: tuple[str, ...] = ()) -> dict[str, TargetSet]:
    """The splits a command reads: ``train`` for train and run, ``test`` (its first
    ``evaluation.targets``) for evaluate and run; none of ``skip``."""
    out = {}
    if command in ("train", "run") and "train" not in skip:
        out["train"] = load_targets(spec, "train", make_datasets=make_datasets)
    if command in ("evaluate", "run") and "test" not in skip:
        out["test"] = load_targets(spec, "test", spec.evaluation.targets, make_datasets)
    return out


def make_arms(spec: ExperimentSpec, n_runs: int) -> list:
    """One arm per run (the runs move independently); with ``robot.gui`` the first run's arm is
    shown (pybullet allows one GUI window per process)."""
    headless = spec.robot.model_copy(update={"gui": False})
    return [Arm(spec.robot if b == 0 else headless, step_ms=spec.network.step_ms)
            for b in range(n_runs)]


def make_networks(spec: ExperimentSpec, seeds: list[int]):
    """The per-joint networks of every run: the numba engine (each run stepped on its own cycle),
    or one batched NEST one."""
    if spec.network.backend == "numba":  # the memory the spec implies, before anything is built
        check_network_memory(spec.network, len(seeds), spec.robot.dof)
    if spec.network.backend == "nest":
        return NestJointNetworks(spec.network, len(seeds), spec.robot.dof, list(seeds))
    return RunNetworks(spec.network, len(seeds), spec.robot.dof, list(seeds))


def check_state(state: dict, path: Path, networks) -> None:
    """WeightsError naming ``path`` unless the checkpoint's seeds and weights fit ``networks``."""
    try:
        seeds = [int(x) for x in np.asarray(state["seeds"]).reshape(-1)]
    except (KeyError, TypeError, ValueError):
        raise WeightsError(f"{path}: not a dreach checkpoint (no integer seeds array)") from None
    want = [int(x) for x in networks.seeds]
    if seeds != want:
        raise WeightsError(f"{path}: trained with seeds {seeds}, but runs.seeds is {want}; "
                           "give the same seeds")
    try:
        check_weight_values(state, networks.net)
    except WeightsError as exc:
        raise WeightsError(f"{path}: {str(exc).removeprefix('checkpoint: ')}") from None


def fresh_with_weights(spec: ExperimentSpec, seeds: list[int], networks):
    """New networks, every state as built (cycle 0, no traces, nothing in flight), holding the
    weights of ``networks``: evaluation starts so after training, as ``evaluate`` starts from a
    checkpoint's weights, on either backend (so that ``run`` equals ``train`` then ``evaluate``)."""
    w = np.asarray(networks.state_dict()["w"]).copy()
    if hasattr(networks, "close"):
        networks.close()
    fresh = make_networks(spec, seeds)
    fresh.load_state_dict({**fresh.state_dict(), "w": w})
    return fresh


def load_weights(networks, path: Path, weights_only: bool = False) -> None:
    """Restore a checkpoint into ``networks`` (read only); WeightsError naming the file if it does
    not fit.

    ``weights_only``: take the checkpoint's weights and leave every other state as built (cycle 0,
    no traces, nothing in flight), which both backends can do exactly.
    """
    path = Path(path)
    state = read_npz(path, "weights checkpoint")
    check_state(state, path, networks)
    try:
        if weights_only:
            check_checkpoint(state, ("w",), networks.n_batch, networks.n_joints, networks.net)
            state = {**networks.state_dict(), "w": state["w"]}
        networks.load_state_dict(state)
    except WeightsError as exc:
        raise WeightsError(f"{path}: {str(exc).removeprefix('checkpoint: ')}") from None
    except (TypeError, ValueError, KeyError) as exc:
        raise WeightsError(f"{path}: arrays do not fit this network ({exc})") from None


def load_weight_arrays(networks, state: dict, source: str = "weights") -> None:
    """Give ``networks`` the weights ``w`` of a checkpoint held in memory (every other state as
    built); WeightsError naming ``source`` if they do not fit."""
    try:
        check_checkpoint(state, ("w",), networks.n_batch, networks.n_joints, networks.net)
        networks.load_state_dict({**networks.state_dict(), "w": np.asarray(state["w"])})
    except WeightsError as exc:
        raise WeightsError(f"{source}: {str(exc).removeprefix('checkpoint: ')}") from None
    except (TypeError, ValueError, KeyError) as exc:
        raise WeightsError(f"{source}: arrays do not fit this network ({exc})") from None


def save_weights(networks, path: Path) -> None:
    """Write the networks' checkpoint with stable bytes (temporary file, then rename)."""
    write_npz_atomic(path, networks.state_dict())

"""Sweep tasks: one cell's train-then-test for a group of seeds, or one DoF's IK baseline.

A task carries everything it needs (the spec as a mapping, the target arrays and their digest, the
driver's versions) and returns its rows; it never opens a dataset path nor writes a file, so any
worker anywhere gives the rows of a one-process run. Tasks are ordered most expensive first by a
cost model: dof x (learned + test targets) per seed (the number of network-joint cycles grows with
both), the IK baseline a small fraction of that.
"""

from __future__ import annotations

import hashlib
import os
import socket
import time
from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from pathlib import Path

import numba
import numpy as np

from ..arms.ik.targets import TargetSet
from ..runs.experiment import run_in_memory
from ..spec import ExperimentSpec, PhaseSpec

# IK baseline cost per (joint, test target) relative to a network task's: no network is simulated
# (measured in docs/sweeps.md; only its order among the tasks depends on it).
IK_COST = 0.02


@dataclass(frozen=True)
class Task:
    """One unit of work: ``kind`` snn (train k targets, then test) or ik (the baseline on the test
    targets, independent of k), for ``seeds`` of one DoF."""

    kind: str
    dof: int
    k: int | None
    seeds: tuple[int, ...]
    cost: float

    @property
    def cell(self) -> str:
        """The cell it belongs to: dof{d}_k{k}, or ik_dof{d} for the baseline."""
        return f"dof{self.dof}_k{self.k}" if self.kind == "snn" else f"ik_dof{self.dof}"

    @property
    def name(self) -> str:
        """Cell and seeds, as messages and the manifest name the task."""
        label = "seed" if len(self.seeds) == 1 else "seeds"
        return f"{self.cell} {label} {','.join(str(s) for s in self.seeds)}"


def task_cost(kind: str, dof: int, k: int, n_test: int, n_seeds: int) -> float:
    """The cost model (arbitrary units, proportional to the expected CPU time)."""
    if kind == "ik":
        return IK_COST * dof * n_test * n_seeds
    return float(dof * (k + n_test) * n_seeds)


def make_tasks(spec, n_test: int) -> list[Task]:
    """Every task of ``spec.sweep``, most expensive first (ties: DoF, k, seeds ascending)."""
    sweep = spec.sweep
    seeds = [int(s) for s in spec.runs.seeds]
    g = sweep.seeds_per_task
    groups = [tuple(seeds[i:i + g]) for i in range(0, len(seeds), g)]
    dofs, ks = sorted(set(sweep.dof)), sorted(set(sweep.train_targets))
    tasks = [Task("snn", d, k, grp, task_cost("snn", d, k, n_test, len(grp)))
             for d in dofs for k in ks for grp in groups]
    if spec.evaluation.baseline:  # the baseline does not learn: once per DoF, all seeds
        tasks += [Task("ik", d, None, tuple(seeds), task_cost("ik", d, 0, n_test, len(seeds)))
                  for d in dofs]
    return sorted(tasks, key=lambda t: (-t.cost, t.kind, t.dof, t.k or 0, t.seeds))


def cell_spec(spec: ExperimentSpec, dof: int, train_targets: int, out_dir: Path) -> ExperimentSpec:
    """The spec of one cell: ``dof`` driven joints, learn ``train_targets`` towards, then test."""
    data = spec.model_dump()
    data["sweep"] = None
    data["robot"]["dof"] = dof
    data["schedule"] = [PhaseSpec(reward="towards", targets=train_targets).model_dump()]
    data["output"] = {**data["output"], "dir": str(out_dir), "steps_csv": False, "plots": False}
    return ExperimentSpec.model_validate(data)



# ------------------------------------------------------------------------------------ versions
@lru_cache(maxsize=1)
def code_version() -> str:
    """dreach's version and a digest of its source files: equal only for the same code."""
    try:
        version = metadata.version("dreach")
    except metadata.PackageNotFoundError:
        version = "unknown"
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        digest.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return f"{version}+{digest.hexdigest()[:12]}"


def versions() -> dict[str, str]:
    """What must agree between the driver and every worker (same code, same numerics)."""
    return {"dreach": code_version(), "numpy": np.__version__, "numba": numba.__version__}


def version_mismatch(mine: dict, theirs: dict) -> str:
    """'' if equal, else e.g. 'numba 0.59.0 (driver 0.60.0)'."""
    return ", ".join(f"{k} {theirs.get(k)} (driver {v})" for k, v in mine.items() if theirs.get(k) != v)


# ------------------------------------------------------------------------------------ payload
TARGET_FIELDS = ("ids", "q_deg", "pos_m", "quat_xyzw", "position_only")


def targets_digest(arrays: dict) -> str:
    """sha256 over the target arrays a task carries (checked on the worker)."""
    digest = hashlib.sha256()
    for split in sorted(arrays):
        for name in TARGET_FIELDS:
            a = np.ascontiguousarray(arrays[split][name])
            digest.update(f"{split}/{name}/{a.dtype.str}/{a.shape}".encode())
            digest.update(a.tobytes())
    return digest.hexdigest()


def make_payload(spec, split_targets: dict, dataset_sha256: dict, keep_state: bool,
                 timeout_s: float | None) -> dict:
    """What every task carries besides itself: the spec, the targets and what checks them."""
    arrays = {split: {n: np.asarray(getattr(ts, n)) for n in TARGET_FIELDS}
              for split, ts in split_targets.items()}
    return {"spec": spec.model_dump(mode="json"), "targets": arrays, "digest": targets_digest(arrays),
            "dataset_sha256": dict(dataset_sha256), "versions": versions(),
            "keep_state": keep_state, "timeout_s": timeout_s}


class Deadline:
    """Truthy once ``seconds`` have passed: the closed loop then stops after its cycle."""

    def __init__(self, seconds: float | None) -> None:
        self.at = None if seconds is None else time.monotonic() + seconds

    def __bool__(self) -> bool:
        return self.at is not None and time.monotonic() >= self.at


def where() -> str:
    """This worker's name: the Dask worker's address, or host and pid of a local process."""
    try:
        # deferred: distributed is optional (the dask extra); a local worker has none
        from distributed import get_worker

        return get_worker().address
    except (ImportError, ValueError):
        return f"{socket.gethostname()} pid {os.getpid()}"


def run_task(payload: dict, task: Task) -> dict:
    """Run ``task`` in memory; a dict with its rows, or with ``error`` (one line) if it failed.

    Never raises for a failure of the task itself, so that the driver learns the worker and the
    reason; a lost worker (killed, out of memory) is the executor's to see.
    """
    start, cpu = time.perf_counter(), time.thread_time()
    out = {"worker": where(), "versions": None, "error": None}
    try:
        numba.set_num_threads(1)  # one core per task: the tasks are the parallelism
        out["versions"] = versions()
        bad = version_mismatch(payload["versions"], out["versions"])
        if bad:
            raise RuntimeError(f"refused: this worker has {bad}; install the driver's versions")
        if targets_digest(payload["targets"]) != payload["digest"]:
            raise RuntimeError("the target arrays arrived damaged (digest differs)")
        spec = ExperimentSpec.model_validate(payload["spec"])
        cell = cell_spec(spec, task.dof, task.k or spec.sweep.train_targets[0], Path("."))
        targets = {split: TargetSet(**{**a, "position_only": bool(a["position_only"])})
                   for split, a in payload["targets"].items()}
        names = ("train", "test") if task.kind == "snn" else ("ik",)
        keep = payload["keep_state"] and task.kind == "snn"
        sink = run_in_memory(cell, targets, list(task.seeds), names, keep_state=keep,
                             stop=Deadline(payload["timeout_s"]))
        if sink.interrupted_in is not None:
            raise TimeoutError(f"stopped during stage {sink.interrupted_in}")
        out.update(rows=sink.rows_text(), states=sink.states)
    except TimeoutError:
        out["error"] = f"timed out after {payload['timeout_s']} s (sweep.task_timeout_s)"
    except Exception as exc:  # noqa: BLE001 - reported as one line naming the task and worker
        text = " ".join(str(exc).split()) or "(no message)"
        out["error"] = f"{type(exc).__name__}: {text[:300]}"
    out["wall_s"] = time.perf_counter() - start
    out["cpu_s"] = time.thread_time() - cpu  # this thread's CPU (numba runs in it: one thread)
    return out

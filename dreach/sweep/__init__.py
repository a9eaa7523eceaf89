"""Sweeps (paper Fig. 8): DoF x initially learned targets, every cell a train-then-test run.

The driver loads the datasets once and splits the grid into tasks: one per (cell, group of
``sweep.seeds_per_task`` seeds) plus the IK baseline once per DoF (it does not learn, so it is the
same for every k). Tasks run, most expensive first, on local processes or a Dask cluster
(``sweep.executor``); each carries the target arrays and returns its rows, so workers never open a
dataset path nor write a file. The driver stores each result as it arrives (``.tasks/`` of the
output dir, see :mod:`dreach.sweep.store`), so ``--resume`` runs only the missing tasks, and writes
every output: ``targets.csv`` (every cell's rows, the baseline's under each k), ``fig8.csv``, the
plots and the manifest (executor, scheduler, workers and their versions, every task's worker and
wall time). A run's rows depend on (spec, seed) alone, so the bytes are the same whatever the
executor, the number of workers or the grain.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import sys
import time
from pathlib import Path

import pandas as pd

from ..exceptions import DreachError
from ..files.io import package_versions, sha256_file, write_npz_atomic, write_text_atomic
from ..files.outdir import OutputDir
from ..loop.build import input_files, load_targets
from ..loop.results import TARGET_COLUMNS, csv_header, summarize_targets, write_csv
from ..runs.experiment import ExperimentResult
from ..runs.plots import plot_fig8
from ..snn.batch import combine_states
from ..spec import ExperimentSpec, SweepSpec, resolved_yaml
from .executors import DaskExecutor, LocalExecutor
from .store import STORE_DIR, TaskStore
from .tasks import Task, cell_spec, code_version, make_payload, make_tasks

__all__ = ["run_sweep", "cell_spec", "fig8_table"]

# sweep fields that say where and how tasks run, not what they compute (ignored by the result key)
EXECUTION_FIELDS = ("workers", "executor", "dask_address", "seeds_per_task", "retries",
                    "task_timeout_s", "connect_timeout_s", "no_worker_timeout_s")


class SweepFailed(DreachError):
    """Some tasks failed; the others are kept for ``--resume``."""


def fig8_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Per controller, DoF and learned-target count: reached share, distance, sigma, time."""
    test = cells[cells["phase"] == "test"]
    return summarize_targets(test, by=("controller", "dof", "train_targets"), sort=True)


def result_sha256(spec: ExperimentSpec) -> str:
    """sha256 of the resolved spec without the fields that only say where tasks run: what a
    sweep's results depend on (so a sweep started locally can be resumed on Dask)."""
    defaults = SweepSpec(dof=[1], train_targets=[1])
    sweep = spec.sweep.model_copy(update={f: getattr(defaults, f) for f in EXECUTION_FIELDS})
    text = resolved_yaml(spec.model_copy(update={"sweep": sweep}))
    return hashlib.sha256(text.encode()).hexdigest()


def run_sweep(spec: ExperimentSpec, out_dir: Path, show_progress: bool = True, resume: bool = False,
              overwrite: bool = False, make_datasets: bool = False, resume_hint: str = ""):
    """Run every task of ``spec.sweep`` (only the missing ones with ``resume``) and aggregate;
    returns an ExperimentResult."""
    assert spec.sweep is not None
    start = time.perf_counter()
    out_dir = Path(out_dir)
    # the datasets are read here, once, before any worker starts; tasks carry the arrays
    split_targets = {"train": load_targets(spec, "train", make_datasets=make_datasets),
                     "test": load_targets(spec, "test", spec.evaluation.targets, make_datasets)}
    paths = (spec.dataset.train.path, spec.dataset.test.path)
    datasets = {"train": sha256_file(paths[0]), "test": sha256_file(paths[1])}
    sha = result_sha256(spec)
    owned = OutputDir.claim(out_dir, "run (sweep)", sha, resume=resume, overwrite=overwrite,
                            planned=("targets.csv", "fig8.csv", "fig8a_distance.png", "fig8b_time.png",
                                     "spec.resolved.yaml", STORE_DIR, "weights"),
                            inputs=input_files(spec), resume_hint=resume_hint,
                            rebuildable=(f"{STORE_DIR}/",), replaceable=(f"{STORE_DIR}/",))
    try:
        store = TaskStore(owned, {"spec_sha256": sha, "datasets_sha256": datasets,
                                  "dreach": code_version()})
        return _sweep_in(owned, store, spec, split_targets, datasets, start, show_progress)
    finally:
        owned.release()


def _units(task: Task):
    return [(task.kind, task.dof, task.k, s) for s in task.seeds]


def _executor(sweep: SweepSpec):
    if sweep.executor == "dask":
        return DaskExecutor(sweep.dask_address, sweep.workers, sweep.retries, sweep.connect_timeout_s,
                            sweep.no_worker_timeout_s)
    return LocalExecutor(sweep.workers or os.cpu_count() or 1, sweep.retries)


def _sweep_in(owned, store: TaskStore, spec: ExperimentSpec, split_targets: dict, datasets: dict,
              start: float, show_progress: bool):
    """Run the missing tasks in the claimed dir, storing each result, then the aggregate."""
    sweep = spec.sweep
    keep = sweep.keep_weights
    tasks = make_tasks(spec, len(split_targets["test"]))
    done: dict[tuple, dict] = {}
    if owned.resumed:
        for task in tasks:
            for unit in _units(task):
                rec = store.load(*unit, need_state=keep)
                if rec is not None:
                    done[unit] = {**rec, "resumed": True}
    pending = [t for t in tasks if any(u not in done for u in _units(t))]
    records: dict[str, dict] = {}
    failed: list[str] = []
    executor = _executor(sweep)
    info = {"executor": sweep.executor}
    status = "interrupted"
    try:
        with executor:
            info = executor.info()
            if executor.name == "dask":
                _say(f"dask scheduler {info['scheduler']}, {info['n_workers']} workers"
                     + (f", dashboard {info['dashboard']}" if info["dashboard"] else ""))
            if owned.resumed and done:
                _say(f"resuming: {len(tasks) - len(pending)} of {len(tasks)} tasks already done")
            payload = make_payload(spec, split_targets, datasets, keep, sweep.task_timeout_s)
            with _Progress(len(tasks), len(tasks) - len(pending), show_progress) as progress, \
                    contextlib.closing(executor.run(payload, pending)) as results:  # workers end here
                for task, res in results:
                    rec = {"worker": res["worker"], "wall_s": round(float(res["wall_s"]), 3),
                           "cpu_s": round(float(res.get("cpu_s", 0.0)), 3), "cost": task.cost}
                    if res.get("error"):
                        line = f"task {task.name} failed on {res['worker']}: {res['error']}"
                        progress.say(line)
                        failed.append(task.name)
                        records[task.name] = {**rec, "error": res["error"]}
                    else:
                        for unit in _units(task):
                            seed = unit[3]
                            rows = {stage: text for (stage, s), text in res["rows"].items() if s == seed}
                            state = res["states"].get(seed) if keep else None
                            store.save(*unit, rows, {"worker": rec["worker"], "wall_s": rec["wall_s"],
                                                     "cpu_s": rec["cpu_s"], "task": task.name}, state)
                            done[unit] = {"rows": rows, "state": state, "worker": rec["worker"]}
                        records[task.name] = rec
                    progress.advance()
            status = "failed" if failed else "aggregating"
    except DreachError:  # the scheduler unreachable or lost, a worker refused
        status = "failed"
        raise
    finally:
        _record(owned, spec, info, executor, tasks, done, records, status, start)
    if failed:
        shown = "; ".join(failed[:5]) + (f"; and {len(failed) - 5} more" if len(failed) > 5 else "")
        raise SweepFailed(f"{len(failed)} of {len(tasks)} sweep tasks failed ({shown}); the "
                          f"{len(tasks) - len(failed)} others are kept in {owned.root / STORE_DIR}: "
                          "fix the cause and rerun with --resume")
    cells = _aggregate(owned, spec, done)
    table = fig8_table(cells)
    write_csv(table, owned.path("fig8.csv"))
    if spec.output.plots:
        owned.path("fig8a_distance.png")
        owned.path("fig8b_time.png")
        plot_fig8(table, owned.root)
    _record(owned, spec, info, executor, tasks, done, records, "complete", start)
    return ExperimentResult(owned.root, cells, table, False, time.perf_counter() - start)


def _aggregate(owned, spec: ExperimentSpec, done: dict) -> pd.DataFrame:
    """targets.csv: per cell (DoF, then k) its train, test and baseline rows, runs by seed."""
    sweep = spec.sweep
    seeds = sorted(int(s) for s in spec.runs.seeds)
    frames = []
    for dof in sorted(set(sweep.dof)):
        for k in sorted(set(sweep.train_targets)):
            parts = [done[("snn", dof, k, s)]["rows"].get(stage, "") for stage in ("train", "test")
                     for s in seeds]
            if spec.evaluation.baseline:
                parts += [done[("ik", dof, None, s)]["rows"].get("ik", "") for s in seeds]
            frame = pd.read_csv(io.StringIO(csv_header(TARGET_COLUMNS) + "".join(parts)))
            frame.insert(frame.columns.get_loc("dof") + 1, "train_targets", k)
            frames.append(frame)
            if sweep.keep_weights:
                states = [done[("snn", dof, k, s)]["state"] for s in seeds]
                write_npz_atomic(owned.path(f"weights/dof{dof}_k{k}.npz"), combine_states(states, dof))
    cells = pd.concat(frames, ignore_index=True)
    write_csv(cells, owned.path("targets.csv"))
    write_text_atomic(owned.path("spec.resolved.yaml"), resolved_yaml(spec))
    return cells


def _record(owned, spec: ExperimentSpec, info: dict, executor, tasks: list[Task], done: dict,
            records: dict, status: str, start: float) -> None:
    """The manifest: executor, scheduler, workers seen and their versions, every task."""
    per_task = {}
    for task in tasks:
        if task.name in records:
            per_task[task.name] = records[task.name]
        elif all(u in done for u in _units(task)):
            first = done[_units(task)[0]]
            per_task[task.name] = {"worker": first.get("worker"), "wall_s": first.get("wall_s"),
                                   "cpu_s": first.get("cpu_s"), "cost": task.cost, "resumed": True}
    owned.update(**{
        "status": status, "experiment": spec.name, "seeds": list(spec.runs.seeds),
        "cells": len(set(spec.sweep.dof)) * len(set(spec.sweep.train_targets)),
        **info, "workers_seen": dict(sorted(executor.seen.items())),
        "wall_s": round(time.perf_counter() - start, 3), "tasks": per_task,
        "task_count": len(tasks), "tasks_done": sum(1 for t in per_task.values() if "error" not in t),
        "versions": {**package_versions("dreach", "numpy", "numba", "pybullet", "placo", "pandas"),
                     "dreach_code": code_version()},
    })


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


class _Progress:
    """Tasks done / total, elapsed and ETA (rich), and one-line messages above it."""

    def __init__(self, total: int, done: int, enabled: bool) -> None:
        self.total, self.done, self.enabled = total, done, enabled
        self.progress = None

    def __enter__(self) -> _Progress:
        if self.enabled:
            # deferred: rich.progress (~0.1 s) loads only when a bar is shown
            from rich.console import Console
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self.progress = Progress(TextColumn("[bold]sweep"), BarColumn(), MofNCompleteColumn(),
                                     TextColumn("tasks"), TimeElapsedColumn(), TimeRemainingColumn(),
                                     transient=True, console=Console(stderr=True))
            self.progress.start()
            self.task = self.progress.add_task("sweep", total=self.total, completed=self.done)
        return self

    def advance(self) -> None:
        if self.progress is not None:
            self.progress.advance(self.task)

    def say(self, line: str) -> None:
        if self.progress is not None:
            self.progress.console.print(line, markup=False, highlight=False, soft_wrap=True)
        else:
            _say(line)

    def __exit__(self, *exc) -> None:
        if self.progress is not None:
            self.progress.stop()

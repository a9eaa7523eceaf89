"""Sweeps (paper Fig. 8): DoF x initially learned targets, every cell a train-then-test run.

Cells run in parallel on local processes (one per core by default) or on a Dask cluster
(``sweep.executor: dask``). Each cell batches all run seeds into one engine, writes its own
``targets.csv`` under ``cells/``, and the sweep aggregates them into ``fig8.csv`` and the plots.
"""

from __future__ import annotations

import hashlib
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pandas as pd

from .exceptions import DreachError
from .io import package_versions, write_text_atomic
from .results import summarize_targets, write_csv
from .spec import ExperimentSpec, PhaseSpec, resolved_yaml


def cell_spec(spec: ExperimentSpec, dof: int, train_targets: int, out_dir: Path) -> ExperimentSpec:
    """The spec of one cell: ``dof`` driven joints, learn ``train_targets`` towards, then test."""
    data = spec.model_dump()
    data["sweep"] = None
    data["robot"]["dof"] = dof
    data["schedule"] = [PhaseSpec(reward="towards", targets=train_targets).model_dump()]
    data["output"] = {**data["output"], "dir": str(out_dir), "steps_csv": False, "plots": False}
    return ExperimentSpec.model_validate(data)


def _run_cell(args: tuple) -> tuple[int, int, str, float]:
    data, dof, k, out, opts = args
    import numba

    numba.set_num_threads(1)  # one core per worker process: the cells are the parallelism
    from . import experiment

    spec = cell_spec(ExperimentSpec.model_validate(data), dof, k, Path(out))
    resume = opts["resume"] and (Path(out) / "manifest.json").exists()  # a cell not yet started
    res = experiment.run(spec, Path(out), show_progress=False, resume=resume)
    if res.interrupted:
        raise KeyboardInterrupt
    return dof, k, out, res.wall_s


def fig8_table(cells: pd.DataFrame) -> pd.DataFrame:
    """Per controller, DoF and learned-target count: reached share, distance, sigma, time."""
    test = cells[cells["phase"] == "test"]
    return summarize_targets(test, by=("controller", "dof", "train_targets"), sort=True)


def run_sweep(spec: ExperimentSpec, out_dir: Path, show_progress: bool = True, resume: bool = False,
              overwrite: bool = False, make_datasets: bool = False, resume_hint: str = ""):
    """Run every cell of ``spec.sweep`` and aggregate; returns an ExperimentResult-like object.

    The sweep owns ``out_dir`` and each cell its own ``cells/dof{d}_k{k}`` (resumed or
    overwritten with the sweep); a cell's rows are those of the same cell run alone.
    """
    from .experiment import load_targets, spec_sha256
    from .io import OutputDir

    sweep = spec.sweep
    assert sweep is not None
    start = time.perf_counter()
    out_dir = Path(out_dir)
    # validate the datasets once (generated only if asked), before any worker starts
    load_targets(spec, "train", make_datasets=make_datasets)
    load_targets(spec, "test", spec.evaluation.targets, make_datasets=make_datasets)
    owned = OutputDir.claim(out_dir, "run (sweep)", spec_sha256(spec), resume=resume,
                            overwrite=overwrite, planned=("targets.csv", "fig8.csv", "fig8.png",
                                                          "spec.resolved.yaml"),
                            resume_hint=resume_hint)
    try:
        return _sweep_in(owned, spec, sweep, out_dir, start, show_progress, resume, overwrite)
    finally:
        owned.release()


def _sweep_in(owned, spec: ExperimentSpec, sweep, out_dir: Path, start: float, show_progress: bool,
              resume: bool, overwrite: bool):
    """Every cell of the sweep in the claimed ``out_dir``, then the aggregate tables."""
    from .experiment import ExperimentResult
    from .io import OutputDir

    cells = [f"dof{dof}_k{k}" for dof in sweep.dof for k in sweep.train_targets]
    for name in cells:
        cell_dir = out_dir / "cells" / name
        if overwrite and (cell_dir / "manifest.json").exists():
            cell = OutputDir.claim(cell_dir, "run", "", overwrite=True)
            cell.remove_files()
            cell.release()
            (cell_dir / "manifest.json").unlink(missing_ok=True)
    opts = {"resume": resume and owned.resumed}
    jobs = [
        (spec.model_dump(), dof, k, str(out_dir / "cells" / f"dof{dof}_k{k}"), opts)
        for dof in sweep.dof for k in sweep.train_targets
    ]
    workers = sweep.workers or os.cpu_count() or 1
    if sweep.executor == "dask":
        done = _run_dask(jobs, sweep.dask_address)
    else:
        done = _run_local(jobs, workers, show_progress)
    frames = []
    for _dof, k, cell_out, _ in sorted(done):
        frame = pd.read_csv(Path(cell_out) / "targets.csv")
        frame.insert(frame.columns.get_loc("dof") + 1, "train_targets", k)
        frames.append(frame)
    cells = pd.concat(frames, ignore_index=True)
    write_csv(cells, owned.path("targets.csv"))
    text = resolved_yaml(spec)
    write_text_atomic(owned.path("spec.resolved.yaml"), text)
    wall_s = time.perf_counter() - start
    owned.update(**{
        "status": "complete", "experiment": spec.name, "seeds": list(spec.runs.seeds),
        "spec_sha256": hashlib.sha256(text.encode()).hexdigest(), "cells": len(jobs),
        "workers": 1 if sweep.executor == "local" and workers == 1 else workers,
        "executor": sweep.executor, "wall_s": round(wall_s, 3),
        "cell_wall_s": {f"dof{d}_k{k}": round(w, 3) for d, k, _, w in sorted(done)},
        "versions": package_versions("dreach", "numpy", "numba", "pybullet", "placo", "pandas"),
    })
    table = fig8_table(cells)
    write_csv(table, owned.path("fig8.csv"))
    if spec.output.plots:
        from .plots import plot_fig8

        owned.path("fig8a_distance.png")
        owned.path("fig8b_time.png")
        plot_fig8(table, out_dir)
    return ExperimentResult(out_dir, cells, table, False, time.perf_counter() - start)


def _run_local(jobs, workers: int, show_progress: bool) -> list:
    if workers == 1:
        return [_run_cell(job) for job in jobs]
    from rich.progress import Progress

    results = []
    with ProcessPoolExecutor(max_workers=workers) as pool, Progress(
        transient=True, disable=not show_progress
    ) as progress:
        task = progress.add_task("sweep cells", total=len(jobs))
        for res in pool.map(_run_cell, jobs):
            results.append(res)
            progress.advance(task)
    return results


def _run_dask(jobs, address: str | None) -> list:
    try:
        from dask.distributed import Client
    except ImportError:
        raise DreachError(
            "sweep.executor: dask needs the dask extra; install it with pip install 'dreach[dask]'"
        ) from None
    with Client(address) if address else Client(processes=True) as client:
        return client.gather(client.map(_run_cell, jobs))

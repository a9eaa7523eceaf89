"""``dreach train`` / ``evaluate`` / ``run``: build everything from a spec, loop, write the outputs.

Each command writes into its output directory: ``targets.csv``, ``steps.csv``, ``weights.npz``,
``spec.resolved.yaml`` and ``manifest.json``; every file is written to a temporary file first and
renamed, so an interrupted or failed run never leaves a half-written file.
"""

from __future__ import annotations

import hashlib
import subprocess
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from .exceptions import DatasetError, WeightsError
from .io import ensure_writable_dir, package_versions, write_json_atomic, write_text_atomic
from .results import TARGET_COLUMNS, StepLog, summarize_targets, write_csv
from .runner import (
    IKController,
    LoopResult,
    Pacer,
    Phase,
    SNNController,
    TargetSet,
    closed_loop,
    eval_phase,
    planned_targets,
    train_phases,
)
from .spec import ExperimentSpec, resolved_yaml


@dataclass
class ExperimentResult:
    """What a command produced."""

    out_dir: Path
    targets: pd.DataFrame
    summary: pd.DataFrame
    interrupted: bool
    wall_s: float
    realtime: dict | None = None


# ------------------------------------------------------------------------------------ building
def load_targets(spec: ExperimentSpec, split: str, limit: int | None = None) -> TargetSet:
    """The train or test targets of a spec (generated first if the CSV does not exist yet)."""
    from .ik.dataset import generate_spec_datasets, load_dataset

    split_spec = getattr(spec.dataset, split)
    path = Path(split_spec.path)
    if not path.exists():  # both splits are made together (the test split drops train poses)
        generate_spec_datasets(spec)
    frame = load_dataset(path, spec.robot.n_joints)
    if len(frame) == 0:
        raise DatasetError(f"{path}: the dataset holds no targets")
    return TargetSet.from_frame(frame, spec.robot.n_joints, limit)


def make_arms(spec: ExperimentSpec, n_runs: int) -> list:
    """One arm per run (the runs move independently)."""
    from .arm.env import Arm

    return [Arm(spec.robot, step_ms=spec.network.step_ms) for _ in range(n_runs)]


def make_networks(spec: ExperimentSpec, seeds: list[int]):
    """The per-joint networks of every run, on the spec's backend."""
    if spec.network.backend == "nest":
        from .snn.nest_backend import NestJointNetworks as Engine
    else:
        from .snn.network import JointNetworks as Engine
    return Engine(spec.network, len(seeds), spec.robot.dof, list(seeds))


def load_weights(networks, path: Path, weights_only: bool = False) -> None:
    """Restore a checkpoint into ``networks``; WeightsError naming the file when it does not fit.

    ``weights_only``: take the checkpoint's weights and leave every other state as built (cycle 0,
    no traces, nothing in flight), which both backends can do exactly.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as npz:
            state = {k: npz[k] for k in npz.files}
    except FileNotFoundError:
        raise WeightsError(f"{path}: weights file not found") from None
    except (OSError, ValueError) as exc:
        raise WeightsError(f"{path}: not a readable .npz checkpoint ({exc})") from None
    if "seeds" in state and [int(x) for x in state["seeds"]] != [int(x) for x in networks.seeds]:
        raise WeightsError(
            f"{path}: trained with seeds {[int(x) for x in state['seeds']]}, but runs.seeds is "
            f"{[int(x) for x in networks.seeds]}; give the same seeds"
        )
    try:
        if weights_only:
            from .snn.network import check_checkpoint

            check_checkpoint(state, ("w",), networks.n_batch, networks.n_joints, networks.net)
            state = {**networks.state_dict(), "w": state["w"]}
        networks.load_state_dict(state)
    except WeightsError as exc:
        raise WeightsError(f"{path}: {str(exc).removeprefix('checkpoint: ')}") from None


def save_weights(networks, path: Path) -> None:
    """Write the networks' checkpoint (atomically: temporary file, then rename)."""
    ensure_writable_dir(path.parent)
    networks.save(path)


# ------------------------------------------------------------------------------------- outputs
def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parent, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def _write_outputs(out_dir: Path, spec: ExperimentSpec, results: list[LoopResult],
                   step_logs: list[StepLog], command: str, wall_s: float,
                   extra: dict | None = None) -> tuple[pd.DataFrame, pd.DataFrame]:
    rows = [row for res in results for row in res.target_rows]
    targets = pd.DataFrame(rows, columns=TARGET_COLUMNS)
    write_csv(targets, out_dir / "targets.csv")
    steps = pd.concat([log.frame() for log in step_logs], ignore_index=True) if step_logs \
        else pd.DataFrame()
    if spec.output.steps_csv:
        write_csv(steps, out_dir / "steps.csv")
    text = resolved_yaml(spec)
    write_text_atomic(out_dir / "spec.resolved.yaml", text)
    manifest = {
        "command": command,
        "experiment": spec.name,
        "seeds": list(spec.runs.seeds),
        "spec_sha256": hashlib.sha256(text.encode()).hexdigest(),
        "git_commit": _git_commit(),
        "versions": package_versions("dreach", "numpy", "numba", "pybullet", "placo", "pandas",
                                     "nest-simulator"),
        "wall_s": round(wall_s, 3),
        "interrupted": any(r.interrupted for r in results),
        "steps": [r.steps for r in results],
    }
    manifest.update(extra or {})
    write_json_atomic(out_dir / "manifest.json", manifest)
    return targets, steps


def _progress(total: int | None, label: str) -> tuple[Callable, Callable]:
    """A rich progress bar (targets done, steps, ETA); returns (on_step, close)."""
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                        TextColumn("{task.completed}/{task.total} targets"),
                        TextColumn("step {task.fields[step]}"), TimeElapsedColumn(),
                        TimeRemainingColumn(), transient=True)
    progress.start()
    task = progress.add_task(label, total=total, step=0)

    def on_step(n_done: int, step: int) -> None:
        if step % 25 == 0:
            progress.update(task, completed=n_done, step=step)

    return on_step, progress.stop


def _loop(controller, spec, arms, targets, phases, label, show_progress,
          pacer: Pacer | None = None) -> tuple[LoopResult, StepLog]:
    log = StepLog(enabled=spec.output.steps_csv)
    on_step, close = (_progress(planned_targets(phases, len(arms)), label) if show_progress
                      else (None, lambda: None))
    try:
        res = closed_loop(controller, arms, spec.robot.dof, targets, phases, spec.metrics,
                          list(spec.runs.seeds), log, on_step=on_step, pacer=pacer)
    finally:
        close()
    return res, log


# ------------------------------------------------------------------------------------ commands
def train(spec: ExperimentSpec, out_dir: Path, show_progress: bool = True) -> ExperimentResult:
    """Learn on the training targets with the spec's schedule; write weights and results."""
    return _execute(spec, out_dir, do_train=True, do_eval=False, show_progress=show_progress)


def evaluate(spec: ExperimentSpec, weights: Path, out_dir: Path, learning: str | None = None,
             show_progress: bool = True) -> ExperimentResult:
    """Score the test targets with learning frozen (default) or online, from a checkpoint's
    weights (every other state fresh, so that either backend can evaluate either's checkpoint)."""
    return _execute(spec, out_dir, do_train=False, do_eval=True, weights=weights,
                    learning=learning, show_progress=show_progress)


def run(spec: ExperimentSpec, out_dir: Path, show_progress: bool = True,
        realtime: bool = False) -> ExperimentResult:
    """Train then evaluate every run seed, with the IK baseline beside it.

    ``realtime`` paces every SNN cycle to the wall clock (step_ms) and reports overruns.
    """
    return _execute(spec, out_dir, do_train=True, do_eval=True, show_progress=show_progress,
                    realtime=realtime)


def _execute(spec: ExperimentSpec, out_dir: Path, do_train: bool, do_eval: bool,
             weights: Path | None = None, learning: str | None = None,
             show_progress: bool = True, realtime: bool = False) -> ExperimentResult:
    start = time.perf_counter()
    pacer = Pacer(spec.network.step_ms / 1000.0) if realtime else None
    out_dir = ensure_writable_dir(Path(out_dir))
    seeds = list(spec.runs.seeds)
    # Everything that can fail on bad input is checked before the first simulated step.
    train_targets = load_targets(spec, "train") if do_train else None
    test_targets = load_targets(spec, "test", spec.evaluation.targets) if do_eval else None
    networks = make_networks(spec, seeds)
    if weights is not None:
        load_weights(networks, weights, weights_only=True)
    arms = make_arms(spec, len(seeds))
    results: list[LoopResult] = []
    logs: list[StepLog] = []
    try:
        controller = SNNController(networks)
        interrupted = False
        if do_train:
            res, log = _loop(controller, spec, arms, train_targets, train_phases(spec), "train",
                             show_progress, pacer)
            results.append(res)
            logs.append(log)
            interrupted = res.interrupted
            save_weights(networks, out_dir / "weights.npz")
        if do_eval and not interrupted:
            phase: Phase = eval_phase(spec, len(test_targets), learning)
            res, log = _loop(controller, spec, arms, test_targets, [phase], "test", show_progress,
                             pacer)
            results.append(res)
            logs.append(log)
            interrupted = res.interrupted
            if not interrupted and spec.evaluation.baseline:
                ik = IKController(arms[0].max_step_deg)
                res, log = _loop(ik, spec, arms, test_targets, [phase], "ik baseline",
                                 show_progress)
                results.append(res)
                logs.append(log)
            if not do_train:
                save_weights(networks, out_dir / "weights.npz")
    finally:
        for arm in arms:
            arm.close()
    wall_s = time.perf_counter() - start
    command = "run" if do_train and do_eval else ("train" if do_train else "evaluate")
    targets, steps = _write_outputs(out_dir, spec, results, logs, command, wall_s,
                             {"weights_in": str(weights) if weights else None,
                              "realtime": pacer.stats() if pacer else None})
    summary = summarize_targets(targets)
    if spec.output.plots and not targets.empty:
        from .plots import plot_run

        plot_run(out_dir, targets, steps, spec)
    return ExperimentResult(out_dir, targets, summary, any(r.interrupted for r in results), wall_s,
                            pacer.stats() if pacer else None)


def summary_table(summary: pd.DataFrame) -> str:
    """The summary as an aligned text table (floats to two decimals, blanks for NaN)."""
    if summary.empty:
        return "(no targets finished)"
    fmt = summary.copy()
    for col in fmt.columns:
        if pd.api.types.is_float_dtype(fmt[col]):
            fmt[col] = fmt[col].map(lambda v: "" if pd.isna(v) else f"{v:.2f}")
    return fmt.to_string(index=False)

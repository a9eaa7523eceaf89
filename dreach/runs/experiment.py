"""``dreach train`` / ``evaluate`` / ``run``: build everything from a spec, loop, write the outputs.

A command is a list of stages (closed loops): ``train`` (the schedule), ``test`` (the SNN on the
test targets) and ``ik`` (the classical baseline on them). It owns its output directory (see
:class:`dreach.files.outdir.OutputDir`) and writes ``targets.csv``, ``steps.csv`` (with
``target_poses.csv``: what ``dreach render`` replays), ``weights.npz``, ``spec.resolved.yaml`` and
``manifest.json`` there, each through a temporary file and a rename.

The stages run through one loop (:func:`dreach.runs.stages.run_stages`) into a sink: :class:`FileSink` (the output
dir, with the journals and checkpoints of :mod:`dreach.runs.journal` for resume) or :class:`MemorySink`
(nothing written, rows as DataFrames). What a run is built from is :mod:`dreach.loop.build`.
"""

from __future__ import annotations

import hashlib
import io
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..arms.ik.targets import as_targets
from ..exceptions import DreachError, OutputError, SpecError
from ..files.io import excerpt, package_versions, sha256_file, write_text_atomic
from ..files.outdir import OutputDir
from ..files.signals import StopFlag
from ..loop import (
    Pacer,
    train_phases,
)
from ..loop.adaptation import adaptation
from ..loop.build import (
    command_targets,
    input_files,
    load_weight_arrays,
    load_weights,
    make_arms,
    make_networks,
)
from ..loop.metrics import hold_shares, reach_rule_label
from ..loop.results import (
    STEPS_CSV_COLUMNS,
    TARGET_COLUMNS,
    csv_header,
    csv_rows,
    summarize_targets,
    target_columns,
    write_csv,
)
from ..spec import ExperimentSpec, resolved_yaml
from ..urdf.describe import describe
from .journal import CHECKPOINT, RESUME_DIR, Journal, drop_journal, restore
from .plots import plot_adaptation, plot_run
from .stages import FileSink, MemorySink, command_stages, run_stages

OUTPUT_FILES = ("targets.csv", "steps.csv", "target_poses.csv", "weights.npz", "spec.resolved.yaml",
                "reached.png", "fig9_joint0.png", "adaptation.csv", "adaptation.png", "hold.csv")


@dataclass
class ExperimentResult:
    """What a command produced: its rows (``targets``: targets.csv as read back; ``steps``:
    steps.csv, when the run kept it in memory), the summary table and the trained networks'
    checkpoint (``weights``: the arrays of weights.npz, in memory) or the dir they were written to.
    ``signum`` is the signal that stopped it (None: not stopped)."""

    out_dir: Path | None
    targets: pd.DataFrame
    summary: pd.DataFrame
    interrupted: bool
    wall_s: float
    realtime: dict | None = None
    signum: int | None = None
    steps: pd.DataFrame | None = None
    weights: dict[str, np.ndarray] | None = None
    agent: object | None = None  # an RL agent's trained SB3 model (dreach.agents.rl)


def _git_commit() -> str:
    try:
        out = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True,
                             cwd=Path(__file__).resolve().parent, timeout=5)
        return out.stdout.strip() or "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def spec_sha256(spec: ExperimentSpec) -> str:
    """sha256 of the resolved spec (what ``--resume`` compares)."""
    return hashlib.sha256(resolved_yaml(spec).encode()).hexdigest()


def train(spec: ExperimentSpec, out_dir: Path | None = None, show_progress: bool = True,
          **opts) -> ExperimentResult:
    """Learn on the training targets with the spec's schedule; write weights and results into
    ``out_dir`` (None: nothing written, rows and weights in the result)."""
    return execute(spec, out_dir, "train", show_progress=show_progress, **opts)


def evaluate(spec: ExperimentSpec, weights: Path | dict, out_dir: Path | None = None,
             learning: str | None = None,
             show_progress: bool = True, **opts) -> ExperimentResult:
    """Score the test targets with learning frozen (default) or online, from a checkpoint's
    weights (every other state fresh, so that either backend can evaluate either's checkpoint)."""
    return execute(spec, out_dir, "evaluate", weights=weights, learning=learning,
                    show_progress=show_progress, **opts)


def run(spec: ExperimentSpec, out_dir: Path | None = None, show_progress: bool = True, realtime: bool = False,
        **opts) -> ExperimentResult:
    """Train then evaluate every run seed, with the IK baseline beside it.

    ``realtime`` paces every SNN cycle to the wall clock (step_ms) and reports overruns.
    Options: ``resume``, ``overwrite``, ``make_datasets`` (see :func:`execute`).
    """
    return execute(spec, out_dir, "run", show_progress=show_progress, realtime=realtime, **opts)


def execute(spec: ExperimentSpec, out_dir: Path | None, command: str, weights: Path | dict | None = None,
            learning: str | None = None, show_progress: bool = True, realtime: bool = False,
            resume: bool = False, overwrite: bool = False, make_datasets: bool = False,
            resume_hint: str = "", targets=None, extra_stages: list | None = None) -> ExperimentResult:
    """Check the inputs, claim ``out_dir``, run (or continue) the stages, write the outputs.

    ``targets``: one's own :class:`~dreach.arms.ik.targets.TargetSet` instead of the split the
    command reads (train's for ``train``, test's for ``evaluate`` and ``run``; a dict
    ``{"train": ..., "test": ...}`` for either). ``extra_stages``: the stages of the spec's
    ``agents`` (:func:`dreach.agents.online.agent_stages`), which ``run`` appends."""
    if spec.learner != "snn":
        raise SpecError(f"controller.kind: {spec.learner}: an RL agent's spec runs through "
                        "dreach.train / evaluate / run (dreach.api.command), not the SNN's stages")
    if spec.agents and command == "run" and extra_stages is None:
        raise SpecError("agents: an agent's stages run through dreach.run (dreach.api.command), "
                        "not the SNN's stages alone")
    start = time.perf_counter()
    seeds = list(spec.runs.seeds)
    sha = spec_sha256(spec)
    if resume and spec.network.backend == "nest":
        raise SpecError("network.backend: --resume needs the numba engine (NEST's state cannot be "
                        "checkpointed)")
    if resume and spec.robot.stepping == "dynamic":
        raise SpecError("robot.stepping: --resume needs kinematic stepping (pybullet's dynamic "
                        "state cannot be checkpointed)")
    # Every input is checked before the output dir is touched or a step simulated.
    own = _own_targets(targets, command, spec.robot.n_joints)
    if own and resume:
        raise SpecError("targets: a run on own targets is not resumable (its targets are no file "
                        "the output dir could check); run it again instead")
    split_targets = {**command_targets(spec, command, make_datasets, skip=tuple(own)), **own}
    networks = make_networks(spec, seeds)
    if isinstance(weights, dict):
        load_weight_arrays(networks, weights)
        weights = None
    elif weights is not None:
        load_weights(networks, weights, weights_only=True)
    if out_dir is None:
        with StopFlag() as stop:
            sink = run_in_memory(spec, split_targets, seeds, command=command, learning=learning,
                                 networks=networks, log_steps=spec.output.steps_csv, stop=stop,
                                 extra_stages=extra_stages)
        return _memory_result(spec, command, sink, stop, start)
    inputs = (weights, *input_files(spec))
    out = OutputDir.claim(out_dir, command, sha, resume=resume, overwrite=overwrite,
                          planned=(*OUTPUT_FILES, RESUME_DIR), inputs=inputs, resume_hint=resume_hint)
    try:
        return _run_in_dir(out, spec, command, networks, split_targets, weights, learning,
                           show_progress, realtime, start, extra_stages)
    except DreachError:  # a user error after the claim (a display that cannot open, ...)
        out.update(status="failed")
        raise
    finally:
        out.release()


def _own_targets(targets, command: str, n_joints: int) -> dict:
    """The splits replaced by one's own targets (see :func:`execute`), each checked."""
    if targets is None:
        return {}
    if not isinstance(targets, dict):
        targets = {"train" if command == "train" else "test": targets}
    allowed = {"train": ("train",), "evaluate": ("test",), "run": ("train", "test")}[command]
    bad = [k for k in targets if k not in allowed]
    if bad:
        raise SpecError(f"targets: split {bad[0]!r} is not read by {command}; allowed: "
                        f"{', '.join(allowed)}")
    return {k: as_targets(v, n_joints, f"targets[{k!r}]") for k, v in targets.items()}


def _run_in_dir(out: OutputDir, spec: ExperimentSpec, command: str, networks, split_targets: dict,
                weights: Path | None, learning: str | None, show_progress: bool, realtime: bool,
                start: float, extra_stages: list | None = None) -> ExperimentResult:
    """The stages of ``command`` in the claimed ``out`` (continued from its checkpoint if resumed)."""
    seeds, sha = list(spec.runs.seeds), out.manifest["spec_sha256"]
    do_train = command in ("train", "run")
    weights_sha = sha256_file(weights) if weights is not None else None
    if out.resumed and out.manifest.get("weights_sha256") != weights_sha:
        raise OutputError(f"{out.root}: cannot resume: --weights {weights} is not the checkpoint the "
                          "interrupted run started from (sha256 differs); pass --overwrite")
    if out.resumed and out.manifest.get("learning") != learning:
        raise OutputError(f"{out.root}: cannot resume: the interrupted run used --learning "
                          f"{out.manifest.get('learning')}, not {learning}; pass --overwrite")
    if not out.resumed:
        out.update(weights_sha256=weights_sha, learning=learning)
    if out.resumed and out.manifest.get("status") == "complete":
        drop_journal(out)  # a kill may have come between "complete" and this clean-up
        return _result(out, start, None, None, reach_rule_label(spec.metrics))
    stages = command_stages(spec, command, len(split_targets.get("test", ())), learning, extra_stages)
    journal = Journal(out, seeds, spec.output.steps_csv, [split_targets[s.split] for s in stages],
                      target_columns(spec.perturbed))
    first, state = restore(out, journal, networks, sha)
    if not 0 <= first <= len(stages) or (state is not None and first == len(stages)):
        raise OutputError(f"{out.root / CHECKPOINT}: stage {first} does not exist in {command}; "
                          "pass --overwrite to start over")
    checkpoints = spec.network.backend == "numba" and spec.robot.stepping == "kinematic"
    pacer = Pacer(spec.network.step_ms / 1000.0) if realtime else None
    arms = make_arms(spec, len(seeds))
    sink = FileSink(out, journal, sha, spec.output.checkpoint_s if checkpoints else None,
                    save_weights_after="train" if do_train else "test")
    try:
        with StopFlag() as stop:
            networks, res = run_stages(spec, stages, networks, arms, split_targets, seeds, sink,
                                       first=first, state=state, stop=stop, pacer=pacer,
                                       show_progress=show_progress, log_steps=spec.output.steps_csv)
        signum = (stop.signum or res.signum or 2) if res is not None else None
    finally:
        for arm in arms:
            arm.close()
    info = {"experiment": spec.name, "seeds": seeds, "git_commit": _git_commit(),
            "versions": package_versions("dreach", "numpy", "numba", "pybullet", "placo", "pandas",
                                         "nest-simulator"),
            "weights_in": str(weights) if weights else None,
            "realtime": pacer.stats() if pacer else None}
    _write_outputs(out, spec, journal, len(stages), complete=signum is None,
                   info={**info, "wall_s": round(time.perf_counter() - start, 3)})
    return _result(out, start, pacer, signum, reach_rule_label(spec.metrics))


def run_in_memory(spec: ExperimentSpec, split_targets: dict, seeds: list[int],
                  names: tuple[str, ...] | None = None, *, command: str = "run",
                  learning: str | None = None, networks=None, keep_state: bool = False,
                  log_steps: bool = False, stop=None, extra_stages: list | None = None) -> MemorySink:
    """The one in-memory entry point (the API without an output dir, a sweep task on a worker):
    the stages of ``command`` (only those in ``names``: train, test, ik; None: all) for ``seeds``,
    from targets already loaded, with fresh arms (and fresh networks unless given); nothing is
    read or written.

    Returns the filled :class:`MemorySink`: each stage's rows, the trained weights, with
    ``keep_state`` each run's engine state after training, and where a truthy ``stop`` ended the
    loop (``interrupted_in``, ``res``).
    """
    stages = [s for s in command_stages(spec, command, len(split_targets.get("test", ())), learning,
                                        extra_stages)
              if names is None or s.name in names]
    sink = MemorySink(stages, keep_state=keep_state, seeds=seeds, dof=spec.robot.dof)
    if networks is None and any(s.controller == "snn" for s in stages):
        networks = make_networks(spec, seeds)
    arms = make_arms(spec, len(seeds))
    try:
        networks, sink.res = run_stages(spec, stages, networks, arms, split_targets, seeds, sink,
                                        stop=stop, log_steps=log_steps)
    finally:
        for arm in arms:
            arm.close()
    if hasattr(networks, "close"):
        networks.close()
    return sink


def _memory_result(spec: ExperimentSpec, command: str, sink: MemorySink, stop: StopFlag,
                   start: float) -> ExperimentResult:
    """The result of a command run in memory: its rows as DataFrames and its weights, the same
    values as the files of a run into an output dir."""
    seeds = sink.seeds

    def table(frames: dict[str, pd.DataFrame], columns: list[str]) -> pd.DataFrame:
        # stages in order, runs by seed: the row order of the files
        text = csv_header(columns) + "".join(
            csv_rows(frames[st.name][frames[st.name]["seed"] == seed])
            for st in sink.stages if st.name in frames for seed in sorted(seeds))
        return pd.read_csv(io.StringIO(text))

    targets = table(sink.targets, target_columns(spec.perturbed))
    steps = table(sink.steps, STEPS_CSV_COLUMNS) if spec.output.steps_csv else None
    weights = sink.weights.get("train" if command in ("train", "run") else "test")
    res = sink.res
    signum = (stop.signum or res.signum or 2) if res is not None else None
    return ExperimentResult(None, targets, summarize_targets(targets, rule=reach_rule_label(spec.metrics)),
                            signum is not None, time.perf_counter() - start, None, signum, steps,
                            weights)


def _write_outputs(out: OutputDir, spec: ExperimentSpec, journal: Journal, n_stages: int,
                   complete: bool, info: dict) -> None:
    """targets.csv, steps.csv and target_poses.csv from the journals, the resolved spec, plots
    and the manifest.

    A complete run then drops its journals and checkpoint; an interrupted one keeps them.
    """
    journal.write_table(out.path("targets.csv"), "targets", n_stages)
    if spec.output.steps_csv:
        journal.write_table(out.path("steps.csv"), "steps", n_stages)
        journal.write_poses(out.path("target_poses.csv"), n_stages, spec.robot.n_joints)
    write_text_atomic(out.path("spec.resolved.yaml"), resolved_yaml(spec))
    if not complete:
        out.update(status="interrupted", **info)
        return
    targets = pd.read_csv(out.root / "targets.csv")
    if spec.metrics.hold_report_steps is not None and spec.output.steps_csv and not targets.empty:
        # how still each target was held (docs/precision.md)
        hold = hold_shares(pd.read_csv(out.root / "steps.csv"),
                           pd.read_csv(out.root / "target_poses.csv"),
                           describe(spec.robot).fk_matrix, spec.metrics.hold_report_steps)
        write_csv(hold, out.path("hold.csv"))
    if spec.perturbed and not targets.empty:  # the metrics of adaptation (docs/adaptation.md)
        table = adaptation(targets, [p.name for p in train_phases(spec)], spec.metrics.reach_deg)
        write_csv(table, out.path("adaptation.csv"))
    if spec.output.plots and not targets.empty:
        for name in ("reached.png", "fig9_joint0.png"):
            out.path(name)
        steps = pd.read_csv(out.root / "steps.csv") if spec.output.steps_csv else pd.DataFrame()
        try:
            plot_run(out.root, targets, steps, spec)
            if spec.perturbed:
                plot_adaptation(targets, out.path("adaptation.png"), [p.name for p in train_phases(spec)])
        except OutputError:
            raise  # a file of the dir's own at stake: the run stops
        except Exception as exc:  # noqa: BLE001 - a plot never fails the run's data (written above)
            info = {**info, "plots": f"not drawn ({type(exc).__name__}: "
                                     f"{excerpt((str(exc).splitlines() or [''])[0], 120)})"}
    out.update(status="complete", **info)
    drop_journal(out)


def _result(out: OutputDir, start: float, pacer: Pacer | None, signum: int | None,
            rule: str | None = None) -> ExperimentResult:
    path = out.root / "targets.csv"
    targets = pd.read_csv(path) if path.exists() else pd.DataFrame(columns=TARGET_COLUMNS)
    return ExperimentResult(out.root, targets, summarize_targets(targets, rule=rule), signum is not None,
                            time.perf_counter() - start, pacer.stats() if pacer else None, signum)


# What the terminal shows of a summary (every column is in the DataFrame), under the names the
# DataFrame and summary.csv give them: the paper's, then the end-effector error a robotics user reads.
TERMINAL_COLUMNS = (
    "controller", "phase", "reward", "targets", "reached_pct", "mean_dist_deg", "sigma_deg",
    "steps_to_reach", "ee_pos_median_mm", "ee_pos_p90_mm", "ee_rot_median_deg", "within_10mm_pct",
    "within_5mm_pct",
)


def summary_table(summary: pd.DataFrame, wide: bool = False) -> str:
    """The summary as an aligned text table (floats to two decimals, blanks for NaN): the reach
    rule once above it, then :data:`TERMINAL_COLUMNS` (``wide``: every column)."""
    if summary.empty:
        return "(no targets finished)"
    fmt = summary.copy()
    head = ""
    if not wide:
        if "rule" in fmt.columns and fmt["rule"].nunique() == 1:
            head = f"reach rule: {fmt['rule'].iloc[0]}\n"
            fmt = fmt.drop(columns="rule")
        keep = [c for c in fmt.columns if c in TERMINAL_COLUMNS or c not in _SUMMARY_DETAIL]
        fmt = fmt[keep]
    for col in fmt.columns:
        if pd.api.types.is_float_dtype(fmt[col]):
            whole = col in COUNT_COLUMNS and bool((fmt[col].dropna() % 1 == 0).all())
            fmt[col] = fmt[col].map(lambda v, w=whole: "" if pd.isna(v) else (f"{v:.0f}" if w else f"{v:.2f}"))
    return head + fmt.to_string(index=False)


# counts a table may hold as floats (NaN where they do not apply, as rl-compare's): printed whole
COUNT_COLUMNS = {"dof", "train_targets", "budget_steps", "env_steps", "runs", "targets"}


# summary columns left out of the terminal table (still in the DataFrame and the docs)
_SUMMARY_DETAIL = {"goal", "steps_sd", "ee_pos_err_mm", "ee_rot_err_deg", "within_50mm_pct",
                   "ee_within_50mm_step_median", "ee_within_10mm_step_median",
                   "ee_within_5mm_step_median"}

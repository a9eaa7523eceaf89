"""The one stage loop of every command (:func:`run_stages`): each stage's closed loop, its rows
to a sink, fresh networks holding the trained weights before a later stage; the two sinks
(:class:`FileSink`: the output dir, its journals and checkpoints; :class:`MemorySink`: nothing
written, rows as DataFrames) and the stages of a command."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import pandas as pd

from ..exceptions import OutputError
from ..files.outdir import OutputDir
from ..loop import (
    IKController,
    LoopState,
    Pacer,
    Phase,
    ReachLoop,
    SNNController,
    closed_loop,
    eval_phase,
    frozen_phases,
    planned_targets,
    train_phases,
)
from ..loop.build import (
    fresh_with_weights,
    make_networks,
    save_weights,
)
from ..loop.results import (
    StepLog,
    csv_rows,
    target_columns,
)
from ..snn.batch import split_state
from ..spec import ExperimentSpec
from .journal import CHECKPOINT, Journal, checkpoint


@dataclass(frozen=True)
class Stage:
    """One closed loop of a command: which controller, on which split, with which phases."""

    name: str
    controller: str  # snn, ik, or an RL agent's kind
    split: str  # train or test
    phases: list[Phase] = field(default_factory=list)
    agent: object | None = None  # the controller of an RL agent's stage (dreach.agents.rl.AgentController)
    # a stage that drives its own loops (an RL agent learning beside the network,
    # dreach.agents.online): ``drive(arms, targets, recorder, stop, progress, costs) ->
    # LoopResult``, ``progress`` None or ``(total, label, unit) -> (on_step, close)``
    # (:func:`_progress`), ``costs`` a dict it adds its own costs to (its learning's); never
    # checkpointed inside, so a resume runs it again from its start (the same rows)
    drive: Callable | None = None


def command_stages(spec: ExperimentSpec, command: str, n_test: int, learning: str | None,
                   extra: list[Stage] | None = None) -> list[Stage]:
    """The stages of ``train``, ``evaluate`` or ``run``, in order (``extra``: stages built above
    this layer that ``run`` appends, the RL agents beside a perturbed schedule)."""
    stages = []
    if command in ("train", "run"):
        stages.append(Stage("train", "snn", "train", train_phases(spec)))
    if command in ("evaluate", "run"):
        phase = eval_phase(spec, n_test, learning)
        stages.append(Stage("test", "snn", "test", [phase]))
        if spec.evaluation.baseline:
            stages.append(Stage("ik", "ik", "test", [phase]))
    if command == "run" and spec.perturbed:  # beside the online network, through the same changes
        stages.append(Stage("frozen", "snn", "train", frozen_phases(spec)))
        if spec.evaluation.baseline:
            stages.append(Stage("ik_schedule", "ik", "train", train_phases(spec)))
    if command == "run":
        stages += list(extra or [])
    return stages


def _progress(total: int | None, label: str, unit: str = "targets") -> tuple[Callable, Callable]:
    """A rich progress bar (targets done, steps, ETA; with another ``unit``, e.g. an agent's
    env steps, that count and ETA); returns (on_step, close), ``on_step(n_done, step)``."""
    # deferred: rich.progress (~0.1 s) loads only when a bar is shown (not for the API or sweep workers)
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    steps = [TextColumn("step {task.fields[step]}")] if unit == "targets" else []
    progress = Progress(TextColumn("[bold]{task.description}"), BarColumn(),
                        TextColumn(f"{{task.completed}}/{{task.total}} {unit}"), *steps,
                        TimeElapsedColumn(), TimeRemainingColumn(), transient=True)
    progress.start()
    task = progress.add_task(label, total=total, step=0)

    def on_step(n_done: int, step: int) -> None:
        if step % 25 == 0:
            progress.update(task, completed=n_done, step=step)

    return on_step, progress.stop


class FileSink:
    """Where the stages of a command in an output dir go: rows to the journals, checkpoints at
    target boundaries (every ``checkpoint_s``; None: never) and stage ends, the weights file."""

    def __init__(self, out: OutputDir, journal: Journal, sha: str, checkpoint_s: float | None,
                 save_weights_after: str) -> None:
        self.out, self.journal, self.sha, self.checkpoint_s = out, journal, sha, checkpoint_s
        self.save_weights_after = save_weights_after
        self._last = time.monotonic()

    def on_boundary(self, index: int, networks, recorder: StepLog):
        """The closed loop's boundary callback of stage ``index``."""
        def on_boundary(st: LoopState) -> None:
            if self.checkpoint_s is not None and time.monotonic() - self._last >= self.checkpoint_s:
                checkpoint(self.out, self.journal, networks, self.sha, index, st, recorder)
                self._last = time.monotonic()
        return on_boundary

    def stage_rows(self, index: int, stage: Stage, recorder: StepLog) -> None:
        """Journal what the stage's recorder still holds."""
        self.journal.append(index, recorder)

    def interrupted(self, index: int, stage: Stage, networks, res) -> None:
        """A stage stopped: checkpoint where it stopped, if it stopped between two cycles."""
        if res.clean and self.checkpoint_s is not None:
            checkpoint(self.out, self.journal, networks, self.sha, index, res.state)

    def stage_done(self, index: int, stage: Stage, networks) -> None:
        """After stage ``index`` (before fresh networks replace trained ones): the weights file."""
        if stage.name == self.save_weights_after:
            save_weights(networks, self.out.path("weights.npz"))

    def stage_cost(self, index: int, stage: Stage, costs: dict) -> None:
        """A finished stage's costs appended to the manifest's ``stage_costs``, a list in the order
        the stages ran (``{"stage": name, ...}``; those a resumed run did before its stop stay)."""
        kept = [c for c in self.out.manifest.get("stage_costs", []) if c.get("stage") != stage.name]
        self.out.update(stage_costs=[*kept, {"stage": stage.name, **costs}])

    def next_stage(self, index: int, networks) -> None:
        """Stage ``index`` is next: checkpoint before it."""
        if self.checkpoint_s is not None:
            checkpoint(self.out, self.journal, networks, self.sha, index, None)
        self._last = time.monotonic()


class MemorySink:
    """Where the stages go when nothing is written: rows as DataFrames per stage, the trained
    networks' state, and the stage a stop interrupted."""

    def __init__(self, stages: list[Stage] | None = None, keep_state: bool = False,
                 seeds: list[int] | None = None, dof: int = 0) -> None:
        self.stages, self.keep_state, self.seeds, self.dof = list(stages or []), keep_state, list(seeds or []), dof
        self.res = None  # the interrupted stage's LoopResult (None: every stage ran)
        self.targets: dict[str, pd.DataFrame] = {}
        self.steps: dict[str, pd.DataFrame] = {}
        self.states: dict[int, dict] = {}
        self.weights: dict[str, dict] = {}
        self.costs: dict[str, dict] = {}  # per stage: its wall and CPU seconds (and an agent's learning's)
        self.interrupted_in: str | None = None

    def on_boundary(self, index: int, networks, recorder: StepLog):
        return None

    def stage_rows(self, index: int, stage: Stage, recorder: StepLog) -> None:
        self.targets[stage.name], self.steps[stage.name] = recorder.take()

    def interrupted(self, index: int, stage: Stage, networks, res) -> None:
        self.interrupted_in = stage.name

    def stage_done(self, index: int, stage: Stage, networks) -> None:
        if stage.controller != "snn":
            return
        self.weights[stage.name] = networks.state_dict()
        if stage.name == "train" and self.keep_state:
            parts = split_state(networks.state_dict(), len(self.seeds), self.dof)
            self.states = {int(s): part for s, part in zip(self.seeds, parts, strict=True)}

    def stage_cost(self, index: int, stage: Stage, costs: dict) -> None:
        self.costs[stage.name] = costs

    def next_stage(self, index: int, networks) -> None:
        pass

    def rows_text(self) -> dict[tuple[str, int], str]:
        """``{(stage, seed): targets.csv rows as CSV text}``: the bytes the journals of ``run``
        hold (what a sweep task sends back)."""
        return {(stage, int(seed)): csv_rows(frame[frame["seed"] == seed])
                for stage, frame in self.targets.items() for seed in self.seeds}


def run_stages(spec: ExperimentSpec, stages: list[Stage], networks, arms: list, split_targets: dict,
               seeds: list[int], sink, *, first: int = 0, state: dict | None = None, stop=None,
               pacer: Pacer | None = None, show_progress: bool = False, log_steps: bool = True):
    """The one stage loop of every command: each stage's closed loop from ``first`` on (the first
    continued from ``state``), its rows to ``sink``; trained networks are replaced by fresh ones
    holding their weights before a later stage (``fresh_with_weights``).

    Returns ``(networks, res)``: ``res`` the interrupted stage's LoopResult, or None if all ran.
    """
    for i in range(first, len(stages)):
        stage = stages[i]
        recorder = StepLog(enabled=log_steps, target_columns=target_columns(spec.perturbed))
        cpu0, wall0, costs = time.process_time(), time.perf_counter(), {}
        if stage.drive is not None:
            try:
                res = stage.drive(arms, split_targets[stage.split], recorder, stop,
                                  _progress if show_progress else None, costs)
            finally:
                sink.stage_rows(i, stage, recorder)
            if res.interrupted:  # nothing to checkpoint inside: the stage runs again on resume
                res.clean = False
                sink.interrupted(i, stage, networks, res)
                return networks, res
            sink.stage_done(i, stage, networks)
            sink.stage_cost(i, stage, _costs(cpu0, wall0, costs))
            sink.next_stage(i + 1, networks)
            continue
        if stage.name == "frozen" and not (i == first and state is not None):
            networks = _fresh_networks(spec, seeds, networks)  # from the initial weights again
        controller = SNNController(networks, log_weights=recorder.enabled) \
            if stage.controller == "snn" else stage.agent if stage.agent is not None \
            else IKController(arms[0].max_step_deg)
        if stage.name == "frozen":
            controller.name = "snn_frozen"
        loop = ReachLoop(controller, arms, spec.robot.dof, split_targets[stage.split], stage.phases,
                         spec.metrics, list(seeds), recorder, spec.loop,
                         learns_after=stage.name not in ("test", "frozen"))
        _reset(loop, state if i == first else None, sink)
        on_step, close = (_progress(planned_targets(stage.phases, len(arms)), stage.name)
                          if show_progress else (None, lambda: None))
        try:
            res = closed_loop(loop, on_step=on_step, stop=stop,
                              pacer=pacer if stage.controller == "snn" else None,
                              on_boundary=sink.on_boundary(i, networks, recorder))
        finally:
            close()
            sink.stage_rows(i, stage, recorder)
        if res.interrupted:
            sink.interrupted(i, stage, networks, res)
            return networks, res
        sink.stage_done(i, stage, networks)
        if i == first and state is not None:
            costs["resumed"] = True  # the costs of the part after the checkpoint
        sink.stage_cost(i, stage, _costs(cpu0, wall0, costs))
        if stage.name == "train" and i + 1 < len(stages):
            networks = fresh_with_weights(spec, list(seeds), networks)
        sink.next_stage(i + 1, networks)
    return networks, None


def _costs(cpu0: float, wall0: float, more: dict) -> dict:
    """A stage's wall and CPU seconds since (``wall0``, ``cpu0``) (the process's CPU, every thread
    of it), and what its drive added (``more``)."""
    return {"wall_s": round(time.perf_counter() - wall0, 3),
            "cpu_s": round(time.process_time() - cpu0, 3), **more}


def _fresh_networks(spec: ExperimentSpec, seeds: list[int], old):
    """New networks from the spec's seeded initial weights (the old ones closed)."""
    if hasattr(old, "close"):
        old.close()
    return make_networks(spec, list(seeds))


def _reset(loop: ReachLoop, state_d: dict | None, sink) -> None:
    """Start ``loop`` afresh or from a checkpoint's loop state (OutputError if it does not fit)."""
    if state_d is None:
        loop.reset()
        return
    try:
        loop.reset(state=state_d)
    except (KeyError, ValueError, TypeError, IndexError):
        where = sink.out.root / CHECKPOINT if isinstance(sink, FileSink) else "checkpoint"
        raise OutputError(f"{where}: the loop state does not fit this spec; pass --overwrite to "
                          "start over") from None



"""``dreach rl-compare``: the spiking network beside RL agents and the IK controller on the same
test targets, by the paper's metrics and by environment steps and CPU seconds used to learn.

The spec is an experiment spec with one more section, ``comparison``::

    comparison:
      dof: [1, 3, 6]
      snn_train_targets: [1, 3, 10]       # the SNN learns from this many training targets
      agents:                             # each learns once per seed, up to its largest
        - {kind: sac, budgets: [1000, 3000, 10000, 30000]}   # budget, scored frozen at every one
        - {kind: ppo, budgets: [1000, 10000, 100000], n_envs: 8, hyper: {n_steps: 128}}
      seeds: [0, 1, 2]                    # the agents' seeds (seed: N is short for seeds: [N])
      workers: 0                          # agent trainings at once: 0 one per core, 1 in-process

Every cell (DoF x controller x budget x seed) is scored on the first ``evaluation.targets`` test
targets by the spec's reach rules with learning frozen, through the same loop and row builder as
``dreach evaluate``. The SNN's cells use the spec's ``runs.seeds``. An agent's (kind, DoF, seed)
training is one job; the jobs run in ``workers`` processes (the largest DoF first, the cheapest
first within it), each seeded, so the
rows do not depend on the worker count. Outputs (an owned output dir, atomic writes), the results
first, the same bytes from the same spec on one machine (fresh or resumed): ``targets.csv`` (every
row, with ``train_targets``, ``budget_steps`` and ``env_steps`` columns), ``comparison.csv`` (one
row per cell: the mean over seeds of each seed's metrics, with the SD over seeds of reached %, EE
median and env steps), ``comparison.png`` (reached share and EE error against environment steps,
mean ± SD), ``budget_to_goal.csv`` (each agent's budget to the goal share, mean and SD over
seeds), ``goal_table.csv`` (every learner at the goal share: steps, EE error, held shares),
``ratios.csv`` (SNN / best agent per DoF, whole arm and per joint, with SD) and
``spec.resolved.yaml``; then the measurements (CPU seconds differ between any two runs):
``costs.csv`` (each cell's and seed's CPU seconds to learn), ``goal_costs.csv`` (those of the goal
table's cells, mean and SD), ``ratio_costs.csv`` (the ratios' CPU ratio) and ``timing.json``
(wall and CPU seconds of every job and each part's share of the wall time). Finished cells are
kept in ``cells/`` (an agent's per seed; its rows with their ``cpu_s``): ``--resume`` skips them.

Its sections (the cells, the jobs, the table and the command) are the stages of this one command;
the budget search and the table at the goal share are :mod:`dreach.agents.budget_search`, the
agents themselves :mod:`dreach.agents.rl`.
"""

from __future__ import annotations

import hashlib
import io
import multiprocessing as mp
import os
import signal
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import yaml

from ..exceptions import SpecError
from ..files.io import write_json_atomic, write_text_atomic
from ..files.outdir import OutputDir
from ..loop import eval_phase
from ..loop.build import input_files, load_targets, make_arms
from ..loop.results import TARGET_COLUMNS, csv_header, write_csv
from ..runs import experiment
from ..runs.plots import plot_comparison
from ..runs.stages import MemorySink, Stage, run_stages
from ..spec import AgentPlan, ComparisonSpec, ExperimentSpec, load_comparison, resolved_yaml, spec_with
from ..spec.comparison import snn_specs
from .budget_search import (
    COST_KEYS,
    agent_cells,
    agent_spec,
    bisection,
    budget_to_goal,
    goal_costs,
    goal_table,
    ratio_costs,
    ratio_table,
)
from .learn import deterministic_torch, require_sb3, resolved_hyper

CELL_COLUMNS = ["controller", "dof", "train_targets", "budget_steps", "runs", "targets", "reached_pct",
                "reached_pct_sd", "mean_dist_deg", "sigma_deg", "ee_pos_median_mm", "ee_pos_median_mm_sd",
                "ee_pos_p90_mm", "steps_to_reach", "env_steps", "env_steps_sd"]
SD_COLUMNS = ("reached_pct", "ee_pos_median_mm", "env_steps")  # each with a <name>_sd over seeds
# targets.csv's columns after the loop's: what a row learned from (results, the same bytes every run)
EXTRA_COLUMNS = ["train_targets", "budget_steps", "env_steps"]
# a kept cell's file (cells/) also holds the CPU seconds its learner took: a measurement, which
# goes to costs.csv and never into the result CSVs
CELL_FILE_COLUMNS = TARGET_COLUMNS + EXTRA_COLUMNS + ["cpu_s"]
# costs.csv: one row per cell and seed, in targets.csv's order: the measured CPU seconds to learn
COST_COLUMNS = COST_KEYS + ["env_steps", "cpu_s"]
# the measurements among the outputs (every other CSV holds the same bytes for the same spec)
MEASURED = ("costs.csv", "goal_costs.csv", "ratio_costs.csv", "timing.json")


class Clock:
    """Wall (``perf_counter``) and CPU (``process_time`` of this process) seconds since it was
    made: each cell's, job's and the whole comparison's timing."""

    def __init__(self) -> None:
        self.wall0, self.cpu0 = time.perf_counter(), time.process_time()

    def wall_s(self) -> float:
        return time.perf_counter() - self.wall0

    def cpu_s(self) -> float:
        return time.process_time() - self.cpu0


# ------------------------------------------------------------------------------------ cells
def _learn_steps(train_rows: pd.DataFrame, timeout: int) -> pd.Series:
    """Per seed, the cycles of a training stage: each target's steps to reach, or the timeout."""
    steps = train_rows["steps_to_reach"].fillna(float(timeout))
    return steps.groupby(train_rows["seed"]).sum()


def ik_cell(spec: ExperimentSpec, test_targets) -> pd.DataFrame:
    phase = eval_phase(spec, len(test_targets), "frozen")
    arms = make_arms(spec, 1)
    try:
        sink = MemorySink(seeds=[0], dof=spec.robot.dof)
        run_stages(spec, [Stage("ik", "ik", "test", [phase])], None, arms, {"test": test_targets}, [0],
                   sink, log_steps=False)
    finally:
        for arm in arms:
            arm.close()
    rows = sink.targets["ik"].copy()
    rows["train_targets"], rows["budget_steps"], rows["env_steps"], rows["cpu_s"] = np.nan, np.nan, 0, 0.0
    return rows


def snn_cell(spec: ExperimentSpec, k: int, label: str = "snn") -> pd.DataFrame:
    """The SNN learns from the first ``k`` training targets (towards reward), then is scored
    frozen; env steps = its training cycles, CPU seconds = process time of its training (numba
    compiled beforehand), both means over the spec's seeds (each row keeps its own seed's)."""
    s = spec_with(spec, controller=None, schedule=[{"reward": "towards", "targets": int(k)}],
              evaluation={"learning": "frozen", "baseline": False},
              output={"steps_csv": False, "plots": False})
    clock = Clock()
    trained = experiment.train(s, None, show_progress=False)
    cpu_s = clock.cpu_s()
    tested = experiment.evaluate(s, trained.weights, None, show_progress=False)
    per_seed = _learn_steps(trained.targets, s.metrics.timeout_steps)
    rows = tested.targets.copy()
    rows["controller"] = label
    rows["train_targets"], rows["budget_steps"] = k, np.nan
    rows["env_steps"] = rows["seed"].map(per_seed).astype(float)
    rows["cpu_s"] = cpu_s / len(s.runs.seeds)  # the seeds learn in one engine: CPU shared evenly
    return rows


@dataclass
class AgentJob:
    """One agent's training for one (kind, DoF, seed), scored at each budget of ``todo``; the
    unit of work a worker process runs (picklable: the spec at its DoF and the target arrays)."""

    spec: ExperimentSpec
    plan: AgentPlan
    dof: int
    seed: int
    todo: list[int]
    test_targets: object
    train_targets: object
    goal_pct: float = 95.0

    @property
    def label(self) -> str:
        return f"{self.plan.kind} {self.dof} DoF seed {self.seed}"

    def cost(self) -> float:
        """Estimated CPU seconds. Learning: ~0.2 ms an env step, plus ~9 ms per gradient step of
        batch 256 (SAC, TD3; TQC's critics about three times that) or ~0.03 ms per env step and
        epoch (PPO): docs/rl.md's measurements. Scoring: ~1 ms a cycle, half the test targets
        taken to time out at each budget."""
        n_envs, hyper = resolved_hyper(agent_spec(self.spec, self.plan, self.seed, max(self.todo)))
        if self.plan.kind == "ppo":
            per_step = 2e-4 + 3e-5 * hyper["n_epochs"]
        else:
            grad = 9e-3 * (3.0 if self.plan.kind.startswith("tqc") else 1.0)
            per_step = 2e-4 + grad * hyper["gradient_steps"] / (hyper["train_freq"] * n_envs) * \
                hyper["batch_size"] / 256
        scoring = len(self.todo) * self.spec.evaluation.targets * self.spec.metrics.timeout_steps * 0.5e-3
        return max(self.todo) * per_step + scoring


def run_agent_job(job: AgentJob) -> dict:
    """The job's cells (``[(budget, rows)]``) with its wall and CPU seconds (process time of the
    process that ran it: the learning and the scoring)."""
    clock = Clock()
    cells: list[tuple[int, pd.DataFrame]] = []
    agent_cells(job.spec, job.plan, job.seed, job.test_targets, job.train_targets,
                set(job.plan.budgets) - set(job.todo), lambda budget, rows: cells.append((budget, rows)),
                job.goal_pct)
    return {"cells": cells, "wall_s": clock.wall_s(), "cpu_s": clock.cpu_s()}


def _run_numbered(item: tuple[int, AgentJob]) -> tuple[int, dict]:
    """:func:`run_agent_job` in a worker, returned with the job's place in the list."""
    return item[0], run_agent_job(item[1])


def _worker_init() -> None:
    """A worker process: one thread for torch (as rl.py sets it) and numba (the jobs are the
    parallelism); SIGINT is the driver's to act on (it ends the workers)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    # deferred: numba and torch load in the worker, after its signal handling is set
    import numba

    numba.set_num_threads(1)
    deterministic_torch(require_sb3()[1])


def resolve_workers(workers: int, jobs: int) -> int:
    """Worker processes for ``jobs`` jobs: ``workers`` (0: one per core), at most one per job."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(workers or cores, jobs))


def run_agent_jobs(jobs: list[AgentJob], workers: int, on_done) -> None:
    """Every job (in the order given): in this process if ``workers`` is 1, else in
    ``workers`` spawned processes; ``on_done(job, result)`` in this process as each finishes. On
    an error or a signal here the workers are ended at once."""
    if workers <= 1:
        for job in jobs:
            on_done(job, run_agent_job(job))
        return
    # spawn: a fresh interpreter per worker (torch and numba's threads do not survive a fork)
    pool = mp.get_context("spawn").Pool(workers, initializer=_worker_init)
    finished = False
    try:  # one job per task, queued in the order given
        for i, res in pool.imap_unordered(_run_numbered, list(enumerate(jobs)), chunksize=1):
            on_done(jobs[i], res)
        finished = True
    finally:
        if finished:
            pool.close()
        else:
            pool.terminate()
        pool.join()


def cell_table(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per (controller, dof, train_targets, budget): the paper's metrics of each seed's
    rows, then their mean over the seeds (``runs``); ``reached_pct``, ``ee_pos_median_mm`` and
    ``env_steps`` also get their SD over the seeds (``*_sd``, ddof 1; blank for one seed).
    ``targets``: the test targets per seed; ``steps_to_reach``: the mean over the seeds that
    reached any."""
    keys = ["controller", "dof", "train_targets", "budget_steps"]
    frame = rows.copy()
    for k in ("train_targets", "budget_steps"):
        frame[k] = frame[k].fillna(-1)
    per_seed = frame.groupby([*keys, "seed"], sort=False).agg(
        targets=("reached", "size"),
        reached_pct=("reached", lambda r: 100.0 * float(np.mean(r))),
        mean_dist_deg=("mean_dist_deg", "mean"), sigma_deg=("sigma_deg", "mean"),
        ee_pos_median_mm=("ee_pos_err_mm", "median"),
        ee_pos_p90_mm=("ee_pos_err_mm", lambda e: float(np.quantile(e, 0.9))),
        steps_to_reach=("steps_to_reach", "mean"), env_steps=("env_steps", "mean")).reset_index()
    by = per_seed.groupby(keys, sort=False)
    metrics = [c for c in per_seed.columns if c not in (*keys, "seed", "targets")]
    out = by[metrics].mean()
    out["runs"], out["targets"] = by["seed"].nunique(), by["targets"].max()
    for col in SD_COLUMNS:
        out[f"{col}_sd"] = by[col].std(ddof=1)
    out = out.reset_index()
    for k in ("train_targets", "budget_steps"):
        out[k] = out[k].where(out[k] >= 0)
    return out[CELL_COLUMNS]


def cost_table(rows: pd.DataFrame) -> pd.DataFrame:
    """costs.csv: per cell (controller, dof, train_targets, budget_steps) and seed, in the rows'
    order, its env steps and CPU seconds to learn (``cpu_s``: an agent's up to its snapshot, the
    SNN's training shared over its seeds, 0 for the IK)."""
    frame = rows.copy()
    for k in ("train_targets", "budget_steps"):
        frame[k] = frame[k].fillna(-1)
    out = frame.groupby(COST_KEYS, sort=False).agg(env_steps=("env_steps", "mean"),
                                                   cpu_s=("cpu_s", "mean")).reset_index()
    for k in ("train_targets", "budget_steps"):
        out[k] = out[k].where(out[k] >= 0)
    return out[COST_COLUMNS]


def steps_to_goal(table: pd.DataFrame, dof: int, goal_pct: float) -> dict[str, float]:
    """Per learner at ``dof``: the fewest environment steps of a cell reaching ``goal_pct`` %
    (inf: none did)."""
    out = {}
    for name, grp in table[(table["dof"] == dof) & (table["controller"] != "ik")].groupby("controller"):
        ok = grp[grp["reached_pct"] >= goal_pct]
        out[name] = float(ok["env_steps"].min()) if len(ok) else float("inf")
    return out


def headline(table: pd.DataFrame, comp: ComparisonSpec, to_goal: pd.DataFrame | None = None) -> str:
    """The SNN's environment steps to the goal share at the largest DoF against the best agent's
    (an agent's: the mean over its seeds of each seed's smallest budget at the goal, when
    ``to_goal`` is given, with the SD); one clause per SNN (``snn`` or ``snn_<preset>``)."""
    dof = max(comp.dof)
    need = steps_to_goal(table, dof, comp.goal_reached_pct)
    snns = {name: need.pop(name) for name in list(need) if name == "snn" or name.startswith("snn_")}
    clauses = [_headline_one(table, comp, dof, name, steps, dict(need), to_goal)
               for name, steps in (snns or {"snn": float("inf")}).items()]
    return f"{dof} DoF: " + "; ".join(clauses)


def _headline_one(table, comp, dof, snn_name, snn, need, to_goal) -> str:
    sd: dict[str, float] = {}
    if to_goal is not None:
        for _, r in to_goal[to_goal["dof"] == dof].iterrows():
            if r["controller"] in need:
                need[r["controller"]], sd[r["controller"]] = float(r["budget_mean"]), float(r["budget_sd"])
    if not need:
        return "no RL agent in the comparison"
    best = min(need, key=need.get)
    rl, goal = need[best], f">= {comp.goal_reached_pct:g} % reached"
    who = "the SNN" if snn_name == "snn" else snn_name
    at_dof = table[(table["dof"] == dof) & table["controller"].isin(list(need))]
    if np.isinf(rl):  # no agent got there: the one that came closest, at its largest budget
        last = at_dof.sort_values(["reached_pct", "env_steps"]).iloc[-1]
        best, top = last["controller"], float(at_dof[at_dof["controller"] == last["controller"]]["env_steps"].max())
        closest = f"best {best}: {last['reached_pct']:.0f} % after {last['env_steps']:.0f} steps"
    if np.isinf(snn) and np.isinf(rl):
        return f"neither {who} nor any agent got {goal} ({closest})"
    if np.isinf(rl):
        return (f"{goal}: {who} after {snn:.0f} environment steps; no agent within its "
                f"budget ({closest}): ratio {snn_name}/{best} < {snn / top:.2g}")
    if np.isinf(snn):
        return f"{goal}: not {who}; {best} after {rl:.0f} steps"
    spread = f" ± {sd[best]:.0f}" if np.isfinite(sd.get(best, np.nan)) else ""
    label = "SNN" if snn_name == "snn" else snn_name
    return (f"{goal}: {label} {snn:.0f} environment steps, {best} {rl:.0f}{spread}; ratio "
            f"{snn_name}/{best} = {snn / rl:.3g}")


# ------------------------------------------------------------------------------------ command
def timing_report(wall_s: float, cpu_s: float, workers: int, parts: dict[str, list[float]],
                  jobs: list[dict], agent_wall_s: float) -> dict:
    """What ``timing.json`` holds: the invocation's wall and CPU seconds, each part's (SNN, IK,
    each agent kind, other) wall and CPU seconds and share of the wall time, and every agent job.
    The agent jobs run side by side, so the wall time of the agent phase is split between the
    kinds by their jobs' summed wall seconds; ``other`` is the rest (numba warm-up, reading the
    targets, the table and plot)."""
    out_parts: dict[str, dict] = {name: {"wall_s": w, "cpu_s": c} for name, (w, c) in parts.items()}
    job_wall = sum(j["wall_s"] for j in jobs)
    for kind in dict.fromkeys(j["kind"] for j in jobs):
        mine = [j for j in jobs if j["kind"] == kind]
        kw = sum(j["wall_s"] for j in mine)
        out_parts[kind] = {"wall_s": agent_wall_s * kw / job_wall if job_wall else 0.0,
                           "cpu_s": sum(j["cpu_s"] for j in mine), "jobs": len(mine), "jobs_wall_s": kw}
    known = sum(p["wall_s"] for p in out_parts.values())
    known_cpu = sum(p["cpu_s"] for p in out_parts.values())
    out_parts["other"] = {"wall_s": max(0.0, wall_s - known), "cpu_s": max(0.0, cpu_s - known_cpu)}
    for p in out_parts.values():
        p["share_pct"] = round(100.0 * p["wall_s"] / wall_s, 2) if wall_s > 0 else 0.0
        for k in ("wall_s", "cpu_s", "jobs_wall_s"):
            if k in p:
                p[k] = round(p[k], 3)
    return {"wall_s": round(wall_s, 3), "cpu_s": round(cpu_s, 3), "workers": workers,
            "agent_phase_wall_s": round(agent_wall_s, 3), "parts": out_parts,
            "jobs": [{**j, "wall_s": round(j["wall_s"], 3), "cpu_s": round(j["cpu_s"], 3)} for j in jobs],
            "note": "this invocation only (a --resume times the cells it ran); CPU seconds are "
                    "process_time of this process and of every worker"}


def plan_field(message: str, index: int) -> str:
    """A controller section's one-line error (``controller.hyper.gamma: ...``, from the spec a
    plan sets) as the plan's: ``comparison.agents[index].hyper.gamma: ...``."""
    text = message.removeprefix("<dict>: ")
    if text.startswith("controller."):
        return f"comparison.agents[{index}].{text.removeprefix('controller.')}"
    return f"comparison.agents[{index}]: {text}"


def check_plans(path: str | Path, spec: ExperimentSpec, comp: ComparisonSpec) -> None:
    """Every plan's controller (hyper-parameters, reward, observation, buffer) at every DoF it
    runs at, as its learning will resolve it: SpecError naming ``path`` and the field of
    ``comparison.agents[i]``. What rl-compare checks before anything runs, and ``dreach
    validate`` (the spec layer cannot: the kinds' defaults are this package's)."""
    for dof in comp.dof:
        for i, plan in enumerate(comp.agents):
            if plan in comp.plans_at(dof):
                try:
                    resolved_hyper(spec_with(spec, robot={"dof": int(dof)}, controller=plan.controller()))
                except SpecError as exc:
                    raise SpecError(f"{path}: {plan_field(str(exc), i)}") from None


def run_comparison(path: str | Path, out_dir: str | Path, *, resume: bool = False,
                   overwrite: bool = False, log=print,
                   loaded: tuple[ExperimentSpec, ComparisonSpec] | None = None) -> tuple[pd.DataFrame, str]:
    """Every cell of the comparison in ``path`` into ``out_dir``; returns (comparison table,
    headline). ``loaded``: what :func:`~dreach.spec.load_comparison` gave for ``path`` (a caller
    that read it already; the file is then not read again). With ``comparison.workers`` other
    than 1 the agent jobs run in spawned processes, which import the caller's main module: a
    script calling this needs the usual ``if __name__ == "__main__":`` guard (``dreach
    rl-compare`` has it)."""
    clock = Clock()
    spec, comp = loaded if loaded is not None else load_comparison(path)
    if comp.agents:
        require_sb3()
    check_plans(path, spec, comp)  # every plan's controller, before anything runs, at every DoF
    snns = snn_specs(spec, comp)
    sha = hashlib.sha256((resolved_yaml(spec) + comp.sha_json()).encode()).hexdigest()
    out = OutputDir.claim(out_dir, "rl-compare", sha, resume=resume, overwrite=overwrite,
                          planned=("targets.csv", "comparison.csv", "comparison.png", "spec.resolved.yaml",
                                   "budget_to_goal.csv", "goal_table.csv", "ratios.csv", *MEASURED),
                          inputs=(str(path), *input_files(spec)), rebuildable=("cells/",))
    parts = {"snn": [0.0, 0.0], "ik": [0.0, 0.0]}  # wall, CPU seconds of the cells run here
    try:
        write_text_atomic(out.path("spec.resolved.yaml"), resolved_yaml(spec) + "comparison:\n" + "".join(
            f"  {line}\n" for line in yaml.safe_dump(comp.model_dump(mode="json", exclude={"seed"}),
                                                                   sort_keys=False).splitlines()))

        def cell_name(dof, name, n, seed=None):
            return f"cells/dof{dof}_{name}_{n}" + ("" if seed is None else f"_s{seed}") + ".csv"

        def kept(name: str) -> bool:  # written whole (by this run or the one it resumes)
            return name in out.manifest["files"] and (out.root / name).exists() \
                and name in out.manifest["digests"]

        def have(name: str) -> bool:  # kept from the run this one resumes
            return out.resumed and kept(name)

        def searched(dof, plan, seed) -> list[str] | None:
            """The cells of the bisection of (dof, plan, seed), by budget, as the kept cells walk
            it (the rule its learning run followed); None while one it needs is not kept."""
            def reached_pct(budget: int) -> float | None:
                name = cell_name(dof, plan.kind, budget, seed)
                if not kept(name):
                    return None
                return 100.0 * float(pd.read_csv(io.BytesIO(out.read_own(name, 1 << 30)))["reached"].mean())

            walked = bisection(plan.budgets, plan.search_steps, comp.goal_reached_pct, reached_pct)
            return None if walked is None else [cell_name(dof, plan.kind, b, seed) for b in sorted(walked)]

        def save(name: str, rows: pd.DataFrame) -> None:
            (out.root / "cells").mkdir(exist_ok=True)
            write_csv(rows.reindex(columns=CELL_FILE_COLUMNS), out.path(name))
            log(f"  {name}: {100 * rows['reached'].mean():.1f} % reached, env steps "
                f"{rows['env_steps'].mean():.0f}, CPU {rows['cpu_s'].mean():.1f} s")

        def timed(part: str, make):
            clock = Clock()
            rows = make()
            parts[part][0] += clock.wall_s()
            parts[part][1] += clock.cpu_s()
            return rows

        # targets.csv's rows: the slots' cells in order, each slot one group's (the IK's, an SNN's,
        # an agent's plan for one DoF and seed); a bisection's slot, right after its plan's, is
        # filled once the jobs are done
        slots: list[list[str]] = []
        bisections: list[tuple[list[str], int, AgentPlan, int]] = []
        jobs = []
        for dof in comp.dof:
            s = spec_with(spec, robot={"dof": int(dof)})
            test = load_targets(s, "test", s.evaluation.targets)
            train = load_targets(s, "train")
            log(f"{dof} DoF ({len(test)} test targets)")
            if comp.baseline:
                name = cell_name(dof, "ik", 0)
                slots.append([name])
                if not have(name):
                    save(name, timed("ik", lambda s=s, test=test: ik_cell(s, test)))
            for label, snn in snns.items():
                s_snn = spec_with(snn, robot={"dof": int(dof)})
                snn_names = [cell_name(dof, label, k) for k in comp.snn_train_targets]
                slots.append(snn_names)
                if not all(have(n) for n in snn_names):  # numba compiles outside the timed training
                    snn_cell(spec_with(s_snn, evaluation={"targets": 1}, metrics={"timeout_steps": 20}), 1)
                for k, name in zip(comp.snn_train_targets, snn_names):
                    if not have(name):
                        save(name, timed("snn", lambda s_snn=s_snn, k=k, label=label: snn_cell(s_snn, k, label)))
            for plan in comp.plans_at(dof):
                for seed in comp.seeds:
                    plan_names = [cell_name(dof, plan.kind, b, seed) for b in plan.budgets]
                    slots.append(plan_names)
                    todo = [b for b, n in zip(plan.budgets, plan_names) if not have(n)]
                    if plan.search_steps:
                        slot: list[str] = []
                        slots.append(slot)
                        bisections.append((slot, int(dof), plan, int(seed)))
                        if todo or searched(dof, plan, seed) is None:  # (a fresh run: every budget)
                            # a stop left part of the job: it runs again whole, as a bisection
                            # walks from every budget of its grid, scored in one learning run
                            todo = list(plan.budgets)
                    if todo:
                        jobs.append(AgentJob(s, plan, int(dof), int(seed), todo, test, train,
                                             comp.goal_reached_pct))
        # the largest DoF first (the headline's), the cheapest first within it (estimated; the
        # spec's order between equals): a run stopped early on a busy machine holds the
        # headline's DoF for as many agents as fitted (longest first shortened the tail, but
        # left the headline's cheap agents for last)
        jobs.sort(key=lambda job: (-job.dof, job.cost()))
        workers = resolve_workers(comp.workers, len(jobs)) if jobs else 0
        if jobs:
            log(f"{len(jobs)} agent trainings in {workers} process{'es' if workers > 1 else ''} "
                f"({'spawned workers' if workers > 1 else 'this one'}), the largest DoF first, the cheapest "
                "first within it")
        job_times: list[dict] = []

        def done(job: AgentJob, res: dict) -> None:
            for budget, rows in res["cells"]:
                save(cell_name(job.dof, job.plan.kind, budget, job.seed), rows)
            log(f"  job {job.label}: learned {max(job.todo)} env steps, scored at {len(job.todo)} "
                f"budget{'s' if len(job.todo) > 1 else ''}: wall {res['wall_s']:.1f} s, CPU "
                f"{res['cpu_s']:.1f} s")
            job_times.append({"kind": job.plan.kind, "dof": job.dof, "seed": job.seed, "budgets": job.todo,
                              "wall_s": res["wall_s"], "cpu_s": res["cpu_s"]})

        agent_clock = Clock()
        run_agent_jobs(jobs, workers, done)
        agent_wall = agent_clock.wall_s()
        # every bisection's cells as its kept cells walk it, by budget, in a fresh run as in a
        # resumed one: the rows' order does not depend on which job finished first
        for slot, dof, plan, seed in bisections:
            cells = searched(dof, plan, seed)
            if cells is None:
                raise RuntimeError(f"rl-compare: the bisection of {plan.kind} {dof} DoF seed {seed} "
                                   "lacks a cell after its job ran")
            slot += cells
        names = [n for slot in slots for n in slot]
        text = csv_header(CELL_FILE_COLUMNS) + "".join(
            out.read_own(n, 1 << 30).decode().split("\n", 1)[1] for n in names)
        rows = pd.read_csv(io.StringIO(text))
        # the results, then the measurements (CPU seconds) in files of their own
        write_csv(rows[TARGET_COLUMNS + EXTRA_COLUMNS], out.path("targets.csv"))
        table = cell_table(rows)
        write_csv(table, out.path("comparison.csv"))
        to_goal = budget_to_goal(rows, comp.goal_reached_pct)
        write_csv(to_goal, out.path("budget_to_goal.csv"))
        at_goal = goal_table(rows, comp.goal_reached_pct)
        write_csv(at_goal, out.path("goal_table.csv"))
        ratios = ratio_table(at_goal)
        write_csv(ratios, out.path("ratios.csv"))
        costs = cost_table(rows)
        write_csv(costs, out.path("costs.csv"))
        cpu_at_goal = goal_costs(rows[TARGET_COLUMNS + EXTRA_COLUMNS], costs, comp.goal_reached_pct)
        write_csv(cpu_at_goal, out.path("goal_costs.csv"))
        write_csv(ratio_costs(ratios, cpu_at_goal), out.path("ratio_costs.csv"))
        plot_comparison(table, out.path("comparison.png"))
        line = headline(table, comp, to_goal)
        wall_s = clock.wall_s()
        cpu_s = clock.cpu_s() + (sum(j["cpu_s"] for j in job_times) if workers > 1 else 0.0)
        timing = timing_report(wall_s, cpu_s, workers, parts, job_times, agent_wall)
        write_json_atomic(out.path("timing.json"), timing)
        log(f"timing: {wall_s:.1f} s wall, {cpu_s:.1f} s CPU ({workers or 1} process"
            f"{'es' if workers > 1 else ''} for the agents): " + ", ".join(
                f"{name} {p['share_pct']:.1f} %" for name, p in timing["parts"].items()))
        out.update(status="complete", headline=line, wall_s=round(wall_s, 3))
    finally:
        out.release()
    return table, line

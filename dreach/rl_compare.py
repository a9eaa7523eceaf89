"""``dreach rl-compare``: the spiking network beside RL agents and the IK controller on the same
test targets, by the paper's metrics and by environment steps and CPU seconds used to learn.

The spec is an experiment spec with one more section, ``comparison``::

    comparison:
      dof: [1, 3, 6]
      snn_train_targets: [1, 3, 10]       # the SNN learns from this many training targets
      agents:                             # each learns once, up to its largest budget, and is
        - {kind: sac, budgets: [1000, 3000, 10000, 30000]}   # scored frozen at every budget
        - {kind: ppo, budgets: [1000, 10000, 100000], n_envs: 8, hyper: {n_steps: 128}}

Every cell (DoF x controller x budget) is scored on the first ``evaluation.targets`` test targets
by the spec's reach rules with learning frozen, through the same loop and row builder as
``dreach evaluate``. Outputs (an owned output dir, atomic writes): ``targets.csv`` (every row,
with ``train_targets``, ``budget_steps``, ``env_steps`` and ``cpu_s`` columns), ``comparison.csv``
(one row per cell), ``comparison.png`` (reached share and EE error against environment steps) and
``spec.resolved.yaml``. Finished cells are kept in ``cells/``: ``--resume`` skips them.
"""

from __future__ import annotations

import hashlib
import io
import time
from pathlib import Path
from typing import Literal

import numpy as np
import pandas as pd
from pydantic import Field, ValidationError, field_validator

from . import experiment
from .api import load_spec
from .build import input_files, load_targets, make_arms
from .exceptions import SpecError
from .experiment import MemorySink, Stage, run_stages
from .io import atomic_open, read_input, write_text_atomic
from .loop import eval_phase
from .outdir import OutputDir
from .results import TARGET_COLUMNS, csv_header, write_csv
from .rl import learn, load_agent, require_sb3, resolved_hyper, score_agent
from .spec import ExperimentSpec, HyperValue, _Model, format_validation_error, parse_yaml, resolved_yaml


class AgentPlan(_Model):
    """One RL agent of a comparison: learns up to max(budgets) steps, scored at each budget."""

    kind: Literal["sac", "ppo", "td3"]
    budgets: list[int] = Field(..., min_length=1, max_length=64)
    n_envs: int | None = Field(None, ge=1, le=256)
    reward: Literal["towards", "dense"] = "dense"
    hyper: dict[str, HyperValue] = Field(default_factory=dict)

    @field_validator("budgets")
    @classmethod
    def _ascending(cls, v: list[int]) -> list[int]:
        if any(b < 1 or b > 10**9 for b in v) or sorted(set(v)) != v:
            raise ValueError("budgets must be distinct step counts 1-1e9 in ascending order")
        return v


class ComparisonSpec(_Model):
    """What ``dreach rl-compare`` runs (see the module docstring)."""

    dof: list[int] = Field(..., min_length=1, max_length=64)
    snn_train_targets: list[int] = Field(default_factory=lambda: [1, 3, 10], max_length=64)
    agents: list[AgentPlan] = Field(default_factory=list, max_length=16)
    seed: int = Field(0, ge=0, le=2**31 - 1, description="the agents' seed")
    baseline: bool = Field(True, description="score the IK controller too")
    goal_reached_pct: float = Field(95.0, gt=0.0, le=100.0, description="the share reached whose "
                                    "environment steps the ratio compares")


CELL_COLUMNS = ["controller", "dof", "train_targets", "budget_steps", "runs", "targets", "reached_pct",
                "mean_dist_deg", "sigma_deg", "ee_pos_median_mm", "ee_pos_p90_mm", "steps_to_reach",
                "env_steps", "cpu_s"]
EXTRA_COLUMNS = ["train_targets", "budget_steps", "env_steps", "cpu_s"]


def load_comparison(path: str | Path) -> tuple[ExperimentSpec, ComparisonSpec]:
    """The experiment spec and its ``comparison`` section from a YAML file (one-line SpecError
    naming the field for bad input)."""
    path = Path(path)
    data = parse_yaml(read_input(path, "spec", 1 << 20, SpecError).decode("utf-8", "replace"), str(path))
    if not isinstance(data, dict):
        raise SpecError(f"{path}: (top level): expected a mapping of keys")
    if "comparison" not in data:
        raise SpecError(f"{path}: comparison: missing; rl-compare needs a comparison section "
                        "(dof, snn_train_targets, agents)")
    data = dict(data)
    raw = data.pop("comparison")
    try:
        comp = ComparisonSpec.model_validate(raw)
    except ValidationError as exc:
        raise SpecError(format_validation_error(str(path), exc).replace(": ", ": comparison.", 1)) from None
    spec = load_spec(data, base_dir=path.parent)
    if spec.robot.kind == "ur5" and max(comp.dof) > 6:
        raise SpecError(f"{path}: comparison.dof: {max(comp.dof)} exceeds the ur5's 6 joints")
    return spec, comp


# ------------------------------------------------------------------------------------ cells
def _with(spec: ExperimentSpec, **top) -> ExperimentSpec:
    data = spec.model_dump(mode="json")
    for key, value in top.items():
        if value is None:
            data.pop(key, None)
        elif isinstance(value, dict) and isinstance(data.get(key), dict):
            data[key] = {**data[key], **value}
        else:
            data[key] = value
    return load_spec(data)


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


def snn_cell(spec: ExperimentSpec, k: int) -> pd.DataFrame:
    """The SNN learns from the first ``k`` training targets (towards reward), then is scored
    frozen; env steps = its training cycles, CPU seconds = process time of its training (numba
    compiled beforehand), both means over the spec's seeds (each row keeps its own seed's)."""
    s = _with(spec, controller=None, schedule=[{"reward": "towards", "targets": int(k)}],
              evaluation={"learning": "frozen", "baseline": False},
              output={"steps_csv": False, "plots": False})
    cpu0 = time.process_time()
    trained = experiment.train(s, None, show_progress=False)
    cpu_s = time.process_time() - cpu0
    tested = experiment.evaluate(s, trained.weights, None, show_progress=False)
    per_seed = _learn_steps(trained.targets, s.metrics.timeout_steps)
    rows = tested.targets.copy()
    rows["train_targets"], rows["budget_steps"] = k, np.nan
    rows["env_steps"] = rows["seed"].map(per_seed).astype(float)
    rows["cpu_s"] = cpu_s / len(s.runs.seeds)  # the seeds learn in one engine: CPU shared evenly
    return rows


def agent_cells(spec: ExperimentSpec, plan: AgentPlan, seed: int, test_targets, train_targets,
                done: set[int], on_cell) -> None:
    """Learn once up to the largest budget not in ``done``; score the snapshot at each budget
    (``on_cell(budget, rows)``)."""
    s = _with(spec, controller={"kind": plan.kind, "budget_steps": max(plan.budgets), "seed": seed,
                                "n_envs": plan.n_envs, "reward": plan.reward, "hyper": plan.hyper})
    todo = [b for b in plan.budgets if b not in done]
    if not todo:
        return
    s = _with(s, controller={"budget_steps": max(todo)})
    res = learn(s, train_targets, snapshots=tuple(todo))
    for snap, budget in zip(res.snapshots, todo):
        rows = score_agent(s, load_agent(plan.kind, snap.agent), test_targets)
        rows["train_targets"], rows["budget_steps"] = np.nan, budget
        rows["env_steps"], rows["cpu_s"] = snap.env_steps, snap.cpu_s
        on_cell(budget, rows)


def cell_table(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per (controller, dof, train_targets, budget): the paper's metrics over its rows."""
    keys = ["controller", "dof", "train_targets", "budget_steps"]
    frame = rows.copy()
    for k in ("train_targets", "budget_steps"):
        frame[k] = frame[k].fillna(-1)
    out = frame.groupby(keys, sort=False).agg(
        runs=("seed", "nunique"), targets=("reached", "size"),
        reached_pct=("reached", lambda r: 100.0 * float(np.mean(r))),
        mean_dist_deg=("mean_dist_deg", "mean"), sigma_deg=("sigma_deg", "mean"),
        ee_pos_median_mm=("ee_pos_err_mm", "median"),
        ee_pos_p90_mm=("ee_pos_err_mm", lambda e: float(np.quantile(e, 0.9))),
        steps_to_reach=("steps_to_reach", "mean"), env_steps=("env_steps", "mean"),
        cpu_s=("cpu_s", "mean")).reset_index()
    for k in ("train_targets", "budget_steps"):
        out[k] = out[k].where(out[k] >= 0)
    return out[CELL_COLUMNS]


def steps_to_goal(table: pd.DataFrame, dof: int, goal_pct: float) -> dict[str, float]:
    """Per learner at ``dof``: the fewest environment steps of a cell reaching ``goal_pct`` %
    (inf: none did)."""
    out = {}
    for name, grp in table[(table["dof"] == dof) & (table["controller"] != "ik")].groupby("controller"):
        ok = grp[grp["reached_pct"] >= goal_pct]
        out[name] = float(ok["env_steps"].min()) if len(ok) else float("inf")
    return out


def headline(table: pd.DataFrame, comp: ComparisonSpec) -> str:
    """The SNN's environment steps to the goal share at the largest DoF against the best agent's."""
    dof = max(comp.dof)
    need = steps_to_goal(table, dof, comp.goal_reached_pct)
    snn = need.pop("snn", float("inf"))
    if not need:
        return f"{dof} DoF: no RL agent in the comparison"
    best = min(need, key=need.get)
    rl, goal = need[best], f">= {comp.goal_reached_pct:g} % reached"
    at_dof = table[(table["dof"] == dof) & table["controller"].isin(list(need))]
    if np.isinf(rl):  # no agent got there: the one that came closest, at its largest budget
        last = at_dof.sort_values(["reached_pct", "env_steps"]).iloc[-1]
        best, top = last["controller"], float(at_dof[at_dof["controller"] == last["controller"]]["env_steps"].max())
        closest = f"best {best}: {last['reached_pct']:.0f} % after {last['env_steps']:.0f} steps"
    if np.isinf(snn) and np.isinf(rl):
        return f"{dof} DoF: neither the SNN nor any agent got {goal} ({closest})"
    if np.isinf(rl):
        return (f"{dof} DoF: {goal}: the SNN after {snn:.0f} environment steps; no agent within its "
                f"budget ({closest}): ratio SNN/{best} < {snn / top:.2g}")
    if np.isinf(snn):
        return f"{dof} DoF: {goal}: not the SNN; {best} after {rl:.0f} steps"
    return (f"{dof} DoF: {goal}: SNN {snn:.0f} environment steps, {best} {rl:.0f}; ratio SNN/{best} = "
            f"{snn / rl:.3g}")


def plot(table: pd.DataFrame, path: Path) -> None:
    """Reached share and EE error median against environment steps, per controller and DoF."""
    # deferred: matplotlib is heavy and only the plot needs it
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    styles = {"snn": "o-", "sac": "s-", "ppo": "^-", "td3": "d-"}
    dofs = sorted(table["dof"].unique())
    colors = dict(zip(dofs, plt.rcParams["axes.prop_cycle"].by_key()["color"]))
    for (name, dof), grp in table[table["controller"] != "ik"].groupby(["controller", "dof"]):
        grp = grp.sort_values("env_steps")
        x = grp["env_steps"].clip(lower=1)
        for ax, col in zip(axes, ("reached_pct", "ee_pos_median_mm")):
            ax.plot(x, grp[col], styles.get(name, "x-"), color=colors[dof], label=f"{name} {dof} DoF")
    for _, r in table[table["controller"] == "ik"].iterrows():
        axes[0].axhline(r["reached_pct"], color=colors[r["dof"]], ls=":", lw=0.8)
    axes[0].set_ylabel("reached (%), paper's rule")
    axes[1].set_ylabel("end-effector error, median (mm)")
    axes[1].set_yscale("log")
    for ax in axes:
        ax.set_xscale("log")
        ax.set_xlabel("environment steps used to learn (150 ms cycles)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    fig.suptitle("same test targets, learning frozen (dotted: IK controller)")
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, dpi=110, format="png")
    plt.close(fig)


# ------------------------------------------------------------------------------------ command
def run_comparison(path: str | Path, out_dir: str | Path, *, resume: bool = False,
                   overwrite: bool = False, log=print) -> tuple[pd.DataFrame, str]:
    """Every cell of the comparison in ``path`` into ``out_dir``; returns (comparison table,
    headline)."""
    spec, comp = load_comparison(path)
    if comp.agents:
        require_sb3()
    for plan in comp.agents:  # every hyper-parameter checked before anything runs
        resolved_hyper(_with(spec, controller={"kind": plan.kind, "n_envs": plan.n_envs,
                                               "hyper": plan.hyper}))
    sha = hashlib.sha256((resolved_yaml(spec) + comp.model_dump_json()).encode()).hexdigest()
    out = OutputDir.claim(out_dir, "rl-compare", sha, resume=resume, overwrite=overwrite,
                          planned=("targets.csv", "comparison.csv", "comparison.png", "spec.resolved.yaml"),
                          inputs=(str(path), *input_files(spec)))
    columns = TARGET_COLUMNS + EXTRA_COLUMNS
    try:
        write_text_atomic(out.path("spec.resolved.yaml"), resolved_yaml(spec) + "comparison:\n" + "".join(
            f"  {line}\n" for line in __import__("yaml").safe_dump(comp.model_dump(mode="json"),
                                                                   sort_keys=False).splitlines()))

        def cell_name(dof, name, n):
            return f"cells/dof{dof}_{name}_{n}.csv"

        def have(name: str) -> bool:
            return out.resumed and name in out.manifest["files"] and (out.root / name).exists() \
                and name in out.manifest["digests"]

        def save(name: str, rows: pd.DataFrame) -> None:
            (out.root / "cells").mkdir(exist_ok=True)
            write_csv(rows.reindex(columns=columns), out.path(name))
            log(f"  {name}: {100 * rows['reached'].mean():.1f} % reached, env steps "
                f"{rows['env_steps'].mean():.0f}, CPU {rows['cpu_s'].mean():.1f} s")

        names = []
        for dof in comp.dof:
            s = _with(spec, robot={"dof": int(dof)})
            if comp.snn_train_targets:  # numba compiles outside any timed training (at this DoF)
                snn_cell(_with(s, evaluation={"targets": 1}, metrics={"timeout_steps": 20}), 1)
            test = load_targets(s, "test", s.evaluation.targets)
            train = load_targets(s, "train")
            log(f"{dof} DoF ({len(test)} test targets)")
            if comp.baseline:
                name = cell_name(dof, "ik", 0)
                names.append(name)
                if not have(name):
                    save(name, ik_cell(s, test))
            for k in comp.snn_train_targets:
                name = cell_name(dof, "snn", k)
                names.append(name)
                if not have(name):
                    save(name, snn_cell(s, k))
            for plan in comp.agents:
                plan_names = {b: cell_name(dof, plan.kind, b) for b in plan.budgets}
                names += list(plan_names.values())
                done = {b for b, n in plan_names.items() if have(n)}
                agent_cells(s, plan, comp.seed, test, train, done,
                            lambda b, rows, pn=plan_names: save(pn[b], rows))
        text = csv_header(columns) + "".join(
            read_input(out.root / n, "cell rows", 1 << 30).decode().split("\n", 1)[1] for n in names)
        rows = pd.read_csv(io.StringIO(text))
        write_csv(rows, out.path("targets.csv"))
        table = cell_table(rows)
        write_csv(table, out.path("comparison.csv"))
        plot(table, out.path("comparison.png"))
        line = headline(table, comp)
        out.update(status="complete", headline=line)
    finally:
        out.release()
    return table, line

"""The budget search of ``dreach rl-compare``: one learning run per agent, DoF and seed, its
snapshots scored at the plan's budgets and then, by bisection, between the last budget under the
goal share reached and the first at it; each seed's smallest budget at the goal, and the
comparison's table at the goal (every learner's steps and precision there, the ratios SNN / best
agent per DoF), all from the rows of ``targets.csv``; beside them the CPU seconds to learn of
those cells and their ratio, from the rows with their ``cpu_s`` (a measurement: its own files)."""

from __future__ import annotations

import numpy as np
import pandas as pd

from ..exceptions import DreachError
from ..spec import AgentPlan, ExperimentSpec, spec_with
from .agent_file import load_agent
from .rl import learn, score_agent


def agent_spec(spec: ExperimentSpec, plan: AgentPlan, seed: int, budget: int) -> ExperimentSpec:
    return spec_with(spec, controller={**plan.controller(), "budget_steps": int(budget), "seed": int(seed)})


def search_budgets(grid: list[int], rounds: int) -> list[int]:
    """The budgets a bisection of ``rounds`` rounds may score between consecutive ``grid``
    budgets: 2**rounds - 1 evenly spaced steps inside each interval (not the grid's own)."""
    out: set[int] = set()
    parts = 2 ** rounds
    for lo, hi in zip(grid, grid[1:]):
        out.update(int(round(lo + (hi - lo) * i / parts)) for i in range(1, parts))
    return sorted(out - set(grid))


def bisection(grid: list[int], rounds: int, goal_pct: float, reached_pct) -> list[int] | None:
    """The budgets a bisection of ``rounds`` rounds scores, in the order it scores them, between
    the last ``grid`` budget under ``goal_pct`` % reached and the first at or over it (none when
    the first budget is at the goal or none is). ``reached_pct(budget)``: that budget's reached
    share [%], asked for the grid's budgets, then for each midpoint the walk needs; None where it
    is not known (not scored yet), which ends the walk with None. The one rule for a learning run
    (which scores as it is asked) and for a resumed comparison (which reads the cells it kept)."""
    pct = {}
    for b in grid:
        pct[b] = reached_pct(b)
        if pct[b] is None:
            return None
    hit = next((b for b in grid if pct[b] >= goal_pct), None)
    if hit is None or hit == grid[0]:
        return []
    lo, hi = grid[grid.index(hit) - 1], hit
    inside = [b for b in search_budgets(grid, rounds) if lo < b < hi]
    walked = []
    while inside:  # the curve taken as rising: the smallest scored budget at the goal
        mid = inside[len(inside) // 2]
        got = reached_pct(mid)
        if got is None:
            return None
        walked.append(mid)
        inside = [b for b in inside if b < mid] if got >= goal_pct else [b for b in inside if b > mid]
    return walked


def agent_cells(spec: ExperimentSpec, plan: AgentPlan, seed: int, test_targets, train_targets,
                done: set[int], on_cell, goal_pct: float = 95.0) -> None:
    """Learn once up to the largest budget not in ``done``; score the snapshot at each budget
    (``on_cell(budget, rows)``). With ``plan.search_steps`` (and every budget scored here), also
    :func:`bisection` between the budgets bracketing ``goal_pct`` % reached, scoring the snapshot
    at each midpoint (the same learning run: snapshots are kept at every budget the bisection may
    need)."""
    todo = [b for b in plan.budgets if b not in done]
    if not todo:
        return
    grid = [b for b in plan.budgets if b <= max(todo)]
    search = plan.search_steps > 0 and set(grid) <= set(todo)
    extra = search_budgets(grid, plan.search_steps) if search else []
    want = sorted(set(todo) | set(extra))
    s = agent_spec(spec, plan, seed, max(todo))
    res = learn(s, train_targets, snapshots=tuple(want))
    snaps = dict(zip(want, res.snapshots))
    reached: dict[int, float] = {}

    def score(budget: int) -> float:
        if budget not in reached:
            snap = snaps[budget]
            rows = score_agent(s, load_agent(s, snap.agent), test_targets)
            rows["train_targets"], rows["budget_steps"] = np.nan, budget
            rows["env_steps"], rows["cpu_s"] = snap.env_steps, snap.cpu_s
            reached[budget] = 100.0 * float(rows["reached"].mean())
            on_cell(budget, rows)
        return reached[budget]

    for budget in todo:
        score(budget)
    if search:
        bisection(grid, plan.search_steps, goal_pct, score)


def budget_to_goal(rows: pd.DataFrame, goal_pct: float) -> pd.DataFrame:
    """Per agent and DoF: each seed's smallest scored budget reaching ``goal_pct`` % (inf: none),
    then their mean and SD over the seeds (``seeds_at_goal``: how many got there)."""
    agents = rows[rows["budget_steps"].notna()]
    out = []
    for (name, dof), grp in agents.groupby(["controller", "dof"], sort=False):
        per_seed = []
        for _, one in grp.groupby("seed"):
            pct = one.groupby("budget_steps")["reached"].mean() * 100.0
            ok = pct[pct >= goal_pct]
            per_seed.append(float(ok.index.min()) if len(ok) else float("inf"))
        got = [b for b in per_seed if np.isfinite(b)]
        all_in = len(got) == len(per_seed)
        out.append({"controller": name, "dof": int(dof), "seeds": len(per_seed), "seeds_at_goal": len(got),
                    "budget_mean": float(np.mean(got)) if all_in else float("inf"),
                    "budget_sd": float(np.std(got, ddof=1)) if all_in and len(got) > 1 else np.nan,
                    "budget_max_scored": float(grp["budget_steps"].max())})
    return pd.DataFrame(out, columns=["controller", "dof", "seeds", "seeds_at_goal", "budget_mean",
                                      "budget_sd", "budget_max_scored"])


GOAL_COLUMNS = ["controller", "dof", "seeds", "seeds_at_goal", "seeds_at_smallest", "env_steps", "env_steps_sd",
                "reached_pct", "ee_pos_median_mm", "ee_pos_median_mm_sd", "ee_pos_p90_mm", "steps_to_reach",
                "held_5mm_pct", "held_10mm_pct", "largest_env_steps", "reached_pct_at_largest"]
# costs.csv's key: a cell (controller, dof, train_targets, budget_steps) and a seed
COST_KEYS = ["controller", "dof", "train_targets", "budget_steps", "seed"]
# goal_costs.csv: the CPU seconds to learn of the goal table's cells (a measurement, not a result)
GOAL_COST_COLUMNS = ["controller", "dof", "seeds", "seeds_at_goal", "cpu_s", "cpu_s_sd"]


def _per_seed_cells(rows: pd.DataFrame) -> pd.DataFrame:
    """One row per (controller, dof, cell, seed): the cell's env steps (and CPU seconds, where
    ``rows`` has them) and the paper's metrics of that seed's test rows. A cell is an agent's
    budget or the SNN's training-target count; ``held_<x>mm_pct``: the share of targets whose EE
    came within x mm and stayed there to the target's last cycle (``ee_within_<x>mm_step`` set)."""
    frame = rows[rows["controller"] != "ik"].copy()
    frame["cell"] = frame["budget_steps"].fillna(-frame["train_targets"].fillna(0))
    cpu = {"cpu_s": ("cpu_s", "mean")} if "cpu_s" in frame.columns else {}
    return frame.groupby(["controller", "dof", "cell", "seed"], sort=False).agg(
        env_steps=("env_steps", "mean"), **cpu,
        reached_pct=("reached", lambda r: 100.0 * float(np.mean(r))),
        ee_pos_median_mm=("ee_pos_err_mm", "median"),
        ee_pos_p90_mm=("ee_pos_err_mm", lambda e: float(np.quantile(e, 0.9))),
        steps_to_reach=("steps_to_reach", "mean"),
        held_5mm_pct=("ee_within_5mm_step", lambda s: 100.0 * float(s.notna().mean())),
        held_10mm_pct=("ee_within_10mm_step", lambda s: 100.0 * float(s.notna().mean()))).reset_index()


def _at_goal(per: pd.DataFrame, goal_pct: float):
    """Per (controller, dof) of :func:`_per_seed_cells`: (name, dof, each seed's cell with the
    fewest env steps at ``goal_pct`` % reached, each seed's largest cell, the seeds at the goal at
    their smallest cell). The one choice of cells for the goal table and its costs."""
    for (name, dof), grp in per.groupby(["controller", "dof"], sort=False):
        at, largest, smallest = [], [], 0
        for _, one in grp.groupby("seed"):
            ok = one[one["reached_pct"] >= goal_pct]
            if len(ok):
                at.append(ok.sort_values("env_steps").iloc[0])
                smallest += int(at[-1]["env_steps"] == one["env_steps"].min())
            largest.append(one.sort_values("env_steps").iloc[-1])
        yield name, int(dof), at, largest, smallest


def _means(row: dict, at: list, every: bool, metrics, with_sd) -> None:
    """``row[m]``: the mean over the seeds' cells ``at`` (blank unless ``every`` seed got there);
    ``row[m_sd]`` for ``with_sd``: their SD (ddof 1; blank for one seed)."""
    for m in metrics:
        vals = [float(r[m]) for r in at]
        row[m] = float(np.nanmean(vals)) if every and not np.all(np.isnan(vals)) else np.nan
    for m in with_sd:
        row[f"{m}_sd"] = float(np.std([float(r[m]) for r in at], ddof=1)) if every and len(at) > 1 else np.nan


def goal_table(rows: pd.DataFrame, goal_pct: float) -> pd.DataFrame:
    """Per learner (SNN or agent) and DoF, at the goal: each seed's cell with the fewest
    environment steps that reached ``goal_pct`` % of the test targets, then the mean over the
    seeds of that cell's env steps, reached share, EE median and p90 [mm], steps to reach and held
    shares (``*_sd``: SD over seeds, ddof 1). Blank metrics when a seed got to no goal
    (``seeds_at_goal`` < ``seeds``); ``largest_env_steps`` and ``reached_pct_at_largest``: the
    mean over seeds at each seed's largest cell, the budget's reach (a claim of "none within
    budget" needs it large). ``seeds_at_smallest``: the seeds at the goal already at their
    smallest cell, whose figure is an upper bound for an agent (its budget to the goal may be
    smaller; for the SNN one training target is the least it learns from). The CPU seconds of
    these cells: :func:`goal_costs`."""
    metrics = ["env_steps", "reached_pct", "ee_pos_median_mm", "ee_pos_p90_mm", "steps_to_reach",
               "held_5mm_pct", "held_10mm_pct"]
    out = []
    for name, dof, at, largest, smallest in _at_goal(_per_seed_cells(rows), goal_pct):
        row = {"controller": name, "dof": dof, "seeds": len(largest), "seeds_at_goal": len(at),
               "seeds_at_smallest": smallest,
               "largest_env_steps": float(np.mean([r["env_steps"] for r in largest])),
               "reached_pct_at_largest": float(np.mean([r["reached_pct"] for r in largest]))}
        _means(row, at, len(at) == len(largest), metrics, ("env_steps", "ee_pos_median_mm"))
        out.append(row)
    return pd.DataFrame(out, columns=GOAL_COLUMNS)


def with_costs(rows: pd.DataFrame, costs: pd.DataFrame) -> pd.DataFrame:
    """targets.csv's ``rows`` with each row's ``cpu_s`` from costs.csv's ``costs`` (by
    :data:`COST_KEYS`; blank for a cell it does not hold), in the rows' order. A cell and seed
    ``costs`` holds twice (two runs' costs.csv concatenated) counts once where its CPU seconds are
    the same; with different ones it is a one-line DreachError naming it (which is meant is not
    known)."""
    def keyed(frame: pd.DataFrame) -> pd.DataFrame:
        frame = frame.copy()
        for k in ("train_targets", "budget_steps"):
            frame[k] = frame[k].astype(float).fillna(-1.0)
        return frame

    cpu = keyed(costs)[[*COST_KEYS, "cpu_s"]].drop_duplicates()
    twice = cpu[cpu.duplicated(COST_KEYS, keep=False)]
    if len(twice):
        key = twice.iloc[0][COST_KEYS]
        same = twice[(twice[COST_KEYS] == key).all(axis=1)]
        cell = ", ".join(f"{k} {_key_text(k, key[k])}" for k in COST_KEYS)
        raise DreachError(f"costs.csv: cpu_s: the cell {cell} has {len(same)} rows with different "
                          f"values ({', '.join(f'{v:g}' for v in same['cpu_s'])}); allowed: one "
                          "cpu_s per cell and seed (of two runs' costs.csv, keep one run's rows of "
                          "a cell both measured)")
    merged = keyed(rows.drop(columns="cpu_s", errors="ignore")).merge(
        cpu, on=COST_KEYS, how="left", validate="many_to_one")
    for k in ("train_targets", "budget_steps"):
        merged[k] = merged[k].where(merged[k] >= 0)
    return merged


def _key_text(key: str, value) -> str:
    """A cell key's value as a message shows it: ``train_targets`` or ``budget_steps`` blank (-1
    in the keyed frame) as ``blank``, a whole number without ``.0``."""
    if isinstance(value, str):
        return value
    value = float(value)
    if key in ("train_targets", "budget_steps") and value < 0:
        return "blank"
    return str(int(value)) if value.is_integer() else f"{value:g}"


def goal_costs(rows: pd.DataFrame, costs: pd.DataFrame, goal_pct: float) -> pd.DataFrame:
    """The CPU seconds to learn of :func:`goal_table`'s cells, from targets.csv's ``rows`` and
    costs.csv's ``costs``: per learner and DoF, the mean and SD (ddof 1) over the seeds of each
    seed's cell at the goal; blank when a seed got to no goal. Its rows are the goal table's, in
    its order."""
    out = []
    for name, dof, at, largest, _ in _at_goal(_per_seed_cells(with_costs(rows, costs)), goal_pct):
        row = {"controller": name, "dof": dof, "seeds": len(largest), "seeds_at_goal": len(at)}
        _means(row, at, len(at) == len(largest), ("cpu_s",), ("cpu_s",))
        out.append(row)
    return pd.DataFrame(out, columns=GOAL_COST_COLUMNS)


RATIO_COLUMNS = ["dof", "snn", "agent", "form", "snn_env_steps", "agent_env_steps", "agent_env_steps_sd",
                 "agent_upper_bound", "ratio", "ratio_sd"]
# ratio_costs.csv: the CPU seconds of ratios.csv's learners and their ratio (a measurement)
RATIO_COST_COLUMNS = ["dof", "snn", "agent", "form", "snn_cpu_s", "agent_cpu_s", "cpu_ratio"]


def ratio_table(goal: pd.DataFrame) -> pd.DataFrame:
    """Per DoF and SNN (``snn`` or ``snn_<preset>``), its env steps to the goal over the best
    agent's, for the best whole-arm agent and the best per-joint one (``_joint`` kinds; the fewest
    mean steps among those whose every seed got there). ``ratio_sd``: the SD of the ratio from both
    sides' SDs over seeds (first order: ratio x sqrt((sd_a/a)^2 + (sd_b/b)^2));
    ``agent_upper_bound``: some of the agent's seeds were at the goal at their smallest budget, so
    its steps are an upper bound and the ratio a lower one. The CPU ratio: :func:`ratio_costs`."""
    ok = goal[goal["seeds_at_goal"] == goal["seeds"]]
    out = []
    for dof, grp in ok.groupby("dof", sort=True):
        snns = grp[grp["controller"].str.fullmatch(r"snn(_.+)?")]
        agents = grp.drop(snns.index)
        for form, pick in (("whole arm", ~agents["controller"].str.endswith("_joint")),
                           ("per joint", agents["controller"].str.endswith("_joint"))):
            cand = agents[pick]
            if cand.empty:
                continue
            best = cand.sort_values("env_steps").iloc[0]
            for _, snn in snns.iterrows():
                r = snn["env_steps"] / best["env_steps"]
                rel = np.hypot(np.nan_to_num(snn["env_steps_sd"]) / snn["env_steps"],
                               np.nan_to_num(best["env_steps_sd"]) / best["env_steps"])
                out.append({"dof": int(dof), "snn": snn["controller"], "agent": best["controller"], "form": form,
                            "snn_env_steps": snn["env_steps"], "agent_env_steps": best["env_steps"],
                            "agent_env_steps_sd": best["env_steps_sd"],
                            "agent_upper_bound": bool(best["seeds_at_smallest"] > 0), "ratio": r, "ratio_sd": r * rel})
    return pd.DataFrame(out, columns=RATIO_COLUMNS)


def ratio_costs(ratios: pd.DataFrame, costs: pd.DataFrame) -> pd.DataFrame:
    """Per row of :func:`ratio_table` (its order): the SNN's and the agent's CPU seconds to learn
    at the goal (:func:`goal_costs`' means) and ``cpu_ratio``, the SNN's over the agent's."""
    cpu = {(r["controller"], int(r["dof"])): float(r["cpu_s"]) for _, r in costs.iterrows()}
    out = []
    for _, r in ratios.iterrows():
        snn, agent = cpu[(r["snn"], int(r["dof"]))], cpu[(r["agent"], int(r["dof"]))]
        out.append({"dof": int(r["dof"]), "snn": r["snn"], "agent": r["agent"], "form": r["form"],
                    "snn_cpu_s": snn, "agent_cpu_s": agent, "cpu_ratio": snn / agent})
    return pd.DataFrame(out, columns=RATIO_COST_COLUMNS)

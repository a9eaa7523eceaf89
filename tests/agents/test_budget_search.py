"""The table at the goal share (goal_table) and the ratios SNN / best agent (ratio_table), on rows
built by hand: each seed's cheapest cell at the goal, the mean and SD over seeds computed here; the
CPU seconds of those cells and their ratio (goal_costs, ratio_costs) beside them, never in them."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from dreach.agents.budget_search import COST_KEYS, goal_costs, goal_table, ratio_costs, ratio_table
from dreach.exceptions import DreachError


def cell(controller, seed, reached, ee_mm, *, budget=np.nan, k=np.nan, env_steps, cpu_s, dof=6):
    n = len(reached)
    return pd.DataFrame({
        "controller": controller, "dof": dof, "seed": seed, "phase": "test", "train_targets": k,
        "budget_steps": budget, "env_steps": float(env_steps), "cpu_s": float(cpu_s),
        "reached": reached, "ee_pos_err_mm": ee_mm,
        "steps_to_reach": [120.0 if r else np.nan for r in reached],
        "ee_within_5mm_step": [30.0 if e <= 5 else np.nan for e in ee_mm],
        "ee_within_10mm_step": [20.0 if e <= 10 else np.nan for e in ee_mm]}, index=range(n))


def rows():
    yes, three = [True] * 4, [True, True, True, False]
    return pd.concat([
        cell("ik", 0, yes, [1.0] * 4, env_steps=0, cpu_s=0),
        cell("snn", 0, yes, [2.0, 4.0, 6.0, 8.0], k=1, env_steps=170, cpu_s=0.5),
        cell("snn", 0, yes, [1.0] * 4, k=3, env_steps=460, cpu_s=1.5),
        cell("snn", 1, three, [2.0] * 4, k=1, env_steps=180, cpu_s=0.5),
        cell("snn", 1, yes, [3.0, 3.0, 12.0, 20.0], k=3, env_steps=450, cpu_s=1.4),
        cell("sac_her", 0, [True, False] * 2, [50.0] * 4, budget=100, env_steps=100, cpu_s=10),
        cell("sac_her", 0, yes, [4.0, 6.0, 9.0, 30.0], budget=200, env_steps=200, cpu_s=20),
        cell("sac_her", 1, yes, [10.0] * 4, budget=100, env_steps=100, cpu_s=12),
        cell("sac_her", 1, yes, [9.0] * 4, budget=200, env_steps=200, cpu_s=22),
        cell("sac_her_joint", 0, yes, [1.0] * 4, budget=50, env_steps=50, cpu_s=5),
        cell("sac_her_joint", 1, three, [1.0] * 4, budget=50, env_steps=50, cpu_s=5),
    ], ignore_index=True)


def test_goal_table_takes_each_seeds_cheapest_cell_at_the_goal():
    goal = goal_table(rows(), 95.0).set_index("controller")
    assert "ik" not in goal.index
    snn = goal.loc["snn"]  # seed 0 at k=1 (170 steps), seed 1 only at k=3 (450)
    assert (snn["seeds"], snn["seeds_at_goal"], snn["seeds_at_smallest"]) == (2, 2, 1)
    assert snn["env_steps"] == pytest.approx(310.0)
    assert snn["env_steps_sd"] == pytest.approx(np.std([170, 450], ddof=1))
    assert snn["ee_pos_median_mm"] == pytest.approx((5.0 + 7.5) / 2)
    p90 = (np.quantile([2, 4, 6, 8], 0.9) + np.quantile([3, 3, 12, 20], 0.9)) / 2
    assert snn["ee_pos_p90_mm"] == pytest.approx(p90)
    assert snn["held_5mm_pct"] == pytest.approx((50.0 + 50.0) / 2)
    assert snn["held_10mm_pct"] == pytest.approx((100.0 + 50.0) / 2)
    assert snn["steps_to_reach"] == pytest.approx(120.0)
    sac = goal.loc["sac_her"]  # seed 0 at 200, seed 1 at 100 (its smallest: an upper bound)
    assert sac["seeds_at_smallest"] == 1
    assert sac["env_steps"] == pytest.approx(150.0)
    assert sac["ee_pos_median_mm"] == pytest.approx((7.5 + 10.0) / 2)
    assert sac["ee_pos_median_mm_sd"] == pytest.approx(np.std([7.5, 10.0], ddof=1))
    assert (sac["largest_env_steps"], sac["reached_pct_at_largest"]) == (200.0, 100.0)
    joint = goal.loc["sac_her_joint"]  # seed 1 never got there: no figure at the goal
    assert (joint["seeds_at_goal"], joint["reached_pct_at_largest"]) == (1, 87.5)
    assert np.isnan(joint["env_steps"]) and np.isnan(joint["ee_pos_median_mm"])
    assert not any("cpu" in c for c in goal_table(rows(), 95.0).columns)  # a measurement: goal_costs


def costs_of(frame: pd.DataFrame) -> pd.DataFrame:
    """costs.csv of the rows: one line per cell and seed, its CPU seconds."""
    return frame.groupby(COST_KEYS, dropna=False, sort=False)["cpu_s"].mean().reset_index()


def test_goal_costs_are_the_cpu_seconds_of_the_goal_tables_cells():
    goal = goal_table(rows(), 95.0)
    costs = goal_costs(rows().drop(columns="cpu_s"), costs_of(rows()), 95.0)  # targets.csv, costs.csv
    assert costs[["controller", "dof", "seeds", "seeds_at_goal"]].equals(
        goal[["controller", "dof", "seeds", "seeds_at_goal"]])  # the goal table's rows, in its order
    cpu = costs.set_index("controller")
    assert cpu.loc["snn", "cpu_s"] == pytest.approx((0.5 + 1.4) / 2)  # seed 0 at k=1, seed 1 at k=3
    assert cpu.loc["snn", "cpu_s_sd"] == pytest.approx(np.std([0.5, 1.4], ddof=1))
    assert cpu.loc["sac_her", "cpu_s"] == pytest.approx((20 + 12) / 2)  # seed 0 at 200, seed 1 at 100
    assert np.isnan(cpu.loc["sac_her_joint", "cpu_s"])  # seed 1 never got there


def test_two_runs_costs_concatenated_count_a_repeated_row_once_and_refuse_two_values_of_a_cell():
    """Two runs' costs.csv concatenated (docs/rl.md): a cell and seed both hold with the same CPU
    seconds counts once (the goal costs are one run's); with different ones, which is meant is
    not known: one line naming costs.csv, cpu_s, the cell and its values, what is allowed."""
    one = goal_costs(rows().drop(columns="cpu_s"), costs_of(rows()), 95.0)
    both = pd.concat([costs_of(rows()), costs_of(rows())], ignore_index=True)
    assert goal_costs(rows().drop(columns="cpu_s"), both, 95.0).equals(one)
    other = costs_of(rows())
    other.loc[(other["controller"] == "snn") & (other["seed"] == 1) & (other["train_targets"] == 1),
              "cpu_s"] = 0.7  # the SNN's training measured again by the second run
    with pytest.raises(DreachError) as err:
        goal_costs(rows().drop(columns="cpu_s"), pd.concat([costs_of(rows()), other]), 95.0)
    assert str(err.value) == (
        "costs.csv: cpu_s: the cell controller snn, dof 6, train_targets 1, budget_steps blank, "
        "seed 1 has 2 rows with different values (0.5, 0.7); allowed: one cpu_s per cell and seed "
        "(of two runs' costs.csv, keep one run's rows of a cell both measured)")


def test_ratios_are_against_the_best_agent_of_each_form_with_the_sd_of_both_sides():
    goal = goal_table(rows(), 95.0)
    ratios = ratio_table(goal)
    assert ratios["form"].tolist() == ["whole arm"]  # the per-joint agent missed with one seed
    r = ratios.iloc[0]
    assert (r["snn"], r["agent"]) == ("snn", "sac_her")
    assert r["ratio"] == pytest.approx(310.0 / 150.0)
    sd_snn, sd_sac = np.std([170, 450], ddof=1), np.std([200, 100], ddof=1)
    assert r["ratio_sd"] == pytest.approx(310.0 / 150.0 * np.hypot(sd_snn / 310.0, sd_sac / 150.0))
    assert not any("cpu" in c for c in ratios.columns)  # a measurement: ratio_costs
    cpu = ratio_costs(ratios, goal_costs(rows().drop(columns="cpu_s"), costs_of(rows()), 95.0))
    assert cpu[["dof", "snn", "agent", "form"]].equals(ratios[["dof", "snn", "agent", "form"]])
    assert cpu.iloc[0]["snn_cpu_s"] == pytest.approx(0.95) and cpu.iloc[0]["agent_cpu_s"] == pytest.approx(16.0)
    assert cpu.iloc[0]["cpu_ratio"] == pytest.approx(0.95 / 16.0)
    assert r["agent_upper_bound"]  # sac_her's seed 1 was at the goal at its smallest budget
    # with the per-joint agent at the goal for both seeds, it is the per-joint row's best
    fixed = rows()
    fixed.loc[fixed["controller"] == "sac_her_joint", "reached"] = True
    both = ratio_table(goal_table(fixed, 95.0))
    assert both["form"].tolist() == ["whole arm", "per joint"]
    assert both.iloc[1]["ratio"] == pytest.approx(310.0 / 50.0)
    # two SNN presets: one row each
    two = pd.concat([fixed, fixed[fixed["controller"] == "snn"].assign(controller="snn_graded")])
    named = pd.concat([two[two["controller"] != "snn"], fixed[fixed["controller"] == "snn"].assign(
        controller="snn_dreach")])
    assert sorted(ratio_table(goal_table(named, 95.0))["snn"].unique()) == ["snn_dreach", "snn_graded"]


def test_agent_jobs_run_the_largest_dof_first_the_cheapest_first_within_it(tmp_path, monkeypatch):
    """A run stopped early on a busy machine holds the headline's DoF for as many agents as fit:
    PPO to 2e5 steps (~0.5 ms a step) after SAC + HER to 1e4 (~9 ms) and the per-joint one to 5e3, SAC + HER's
    1e4 ahead of TQC's 1e4 (three times the gradient cost); seeds in order."""
    import yaml
    from tiny import tiny_spec

    from dreach.agents import rl_compare

    data = tiny_spec(seeds=[0])
    data["comparison"] = {"dof": [1, 2], "snn_train_targets": [], "baseline": False, "seeds": [0, 1],
                          "agents": [{"kind": "ppo", "budgets": [200000], "dof": [2]},
                                     {"kind": "tqc_her", "budgets": [10000]},
                                     {"kind": "sac_her", "budgets": [10000]},
                                     {"kind": "sac_her_joint", "budgets": [2500, 5000], "dof": [2]}]}
    path = tmp_path / "c.yaml"
    path.write_text(yaml.safe_dump(data))
    seen = []

    class Stop(Exception):
        pass

    def record(jobs, workers, on_done):
        seen.extend((j.dof, j.plan.kind, j.seed) for j in jobs)
        raise Stop

    monkeypatch.setattr(rl_compare, "run_agent_jobs", record)
    monkeypatch.setattr(rl_compare, "require_sb3", lambda: None)
    with pytest.raises(Stop):
        rl_compare.run_comparison(path, tmp_path / "out", log=lambda m: None)
    assert seen == [(2, "sac_her_joint", 0), (2, "sac_her_joint", 1), (2, "sac_her", 0), (2, "sac_her", 1),
                    (2, "ppo", 0), (2, "ppo", 1), (2, "tqc_her", 0), (2, "tqc_her", 1),
                    (1, "sac_her", 0), (1, "sac_her", 1), (1, "tqc_her", 0), (1, "tqc_her", 1)]

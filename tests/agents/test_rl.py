"""RL agents (stable-baselines3) as controllers: the spec section, the rows of the same loop as the
SNN's (and as the env's), the agent file, the output-dir rules, and a tiny rl-compare."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from rl_extra import HAVE_SB3, assert_same_target_rows, needs_sb3  # noqa: F401
from tiny import ROOT, dreach, tiny_spec, write_spec

import dreach as dr
from dreach.exceptions import SpecError


def test_without_the_extra_an_agent_spec_is_one_line_naming_the_extra(monkeypatch):
    import sys

    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # import fails as if not installed
    from dreach.exceptions import DreachError

    with pytest.raises(DreachError, match=r"^controller.kind: an RL agent needs stable-baselines3 and "
                       r"torch; install the extra: pip install 'dreach\[rl\]'$"):
        dr.train(dr.load_spec(sac_spec()))


def sac_spec(**controller) -> dict:
    ctl = {"kind": "sac", "budget_steps": 240, "n_envs": 2,
           "hyper": {"learning_starts": 80, "batch_size": 32, "net_arch": [16, 16]}, **controller}
    return tiny_spec(seeds=[0], controller=ctl)


def test_controller_section_is_checked_and_left_out_of_snn_specs():
    plain = dr.load_spec(tiny_spec())
    assert plain.learner == "snn" and "controller" not in dr.spec.resolved_yaml(plain)
    from dreach.agents.learn import resolved_hyper

    n_envs, hyper = resolved_hyper(dr.load_spec(sac_spec()))
    assert n_envs == 2 and hyper["batch_size"] == 32 and hyper["gamma"] == 0.98
    with pytest.raises(SpecError, match=r"controller.hyper.n_steps: unknown for sac; allowed: "):
        resolved_hyper(dr.load_spec(sac_spec(hyper={"n_steps": 5})))
    with pytest.raises(SpecError, match=r"controller.hyper.gamma: 2.0; allowed: a finite number in 0-1"):
        resolved_hyper(dr.load_spec(sac_spec(hyper={"gamma": 2.0})))
    with pytest.raises(SpecError, match=r"controller.hyper.batch_size: 100 does not divide"):
        resolved_hyper(dr.load_spec(tiny_spec(controller={"kind": "ppo", "hyper": {"batch_size": 100}})))
    with pytest.raises(SpecError, match=r"controller.kind"):
        dr.load_spec(tiny_spec(controller={"kind": "dqn"}))


def _rl_compare(tmp_path, data: dict):
    """``dreach rl-compare`` of ``data`` written to tmp_path/c.yaml, out tmp_path/cmp: (spec path,
    out dir, the finished process, comparison.csv) after asserting it exited 0."""
    spec_path = write_spec(tmp_path / "c.yaml", data)
    out = tmp_path / "cmp"
    res = dreach("rl-compare", str(spec_path), "--out", str(out))
    assert res.returncode == 0, res.stderr
    return spec_path, out, res, pd.read_csv(out / "comparison.csv")


@needs_sb3
def test_agent_rows_come_from_the_loop_and_equal_the_env_driven_by_predict():
    spec = dr.load_spec(sac_spec())
    run = dr.run(spec)
    assert set(run.targets["controller"]) == {"sac", "ik"}
    assert set(run.targets[run.targets["controller"] == "sac"]["phase"]) == {"train", "test"}
    again = dr.run(spec)  # same spec and seed: the same agent, the same rows
    pd.testing.assert_frame_equal(run.targets, again.targets)
    want = run.targets[(run.targets["controller"] == "sac") & (run.targets["phase"] == "test")]
    env = dr.ReachEnv(spec, split="test")
    rows = []
    for k in range(len(want)):
        obs, info = env.reset(options={"target_index": k, "keep_pose": k > 0})
        while True:
            action, _ = run.agent.predict(obs.astype(np.float32), deterministic=True)
            obs, _, term, trunc, info = env.step(np.clip(action, -1, 1))
            if term or trunc:
                rows.append(info["target_row"])
                break
    env.close()
    assert_same_target_rows(rows, want)


@needs_sb3
@pytest.mark.slow
def test_train_writes_the_agent_evaluate_loads_it_and_resume_is_refused(tmp_path):
    spec_path = write_spec(tmp_path / "s.yaml", sac_spec())
    out = tmp_path / "run"
    res = dreach("train", str(spec_path), "--out", str(out), "--no-progress")
    assert res.returncode == 0, res.stderr
    assert {"agent.zip", "targets.csv", "learn.json", "manifest.json"} <= {p.name for p in out.iterdir()}
    learned = json.loads((out / "learn.json").read_text())
    assert learned["env_steps"] == 240 and learned["cpu_s"] > 0 and learned["controller"] == "sac"
    ev = tmp_path / "ev"
    res = dreach("evaluate", str(spec_path), "--weights", str(out / "agent.zip"), "--out", str(ev),
                 "--no-progress")
    assert res.returncode == 0, res.stderr
    rows = pd.read_csv(ev / "targets.csv")
    whole = dr.run(dr.load_spec(sac_spec()))
    pd.testing.assert_frame_equal(rows, whole.targets[whole.targets["phase"] == "test"].reset_index(drop=True))
    res = dreach("train", str(spec_path), "--out", str(out), "--resume", "--no-progress")
    assert res.returncode == 2 and res.stderr.count("\n") == 1
    assert "controller.kind: sac: --resume is not possible" in res.stderr
    res = dreach("train", str(spec_path), "--out", str(out), "--no-progress")  # taken, no --resume hint
    assert res.returncode == 2 and "--overwrite" in res.stderr and "--resume" not in res.stderr
    snn_weights = tmp_path / "w.npz"
    snn_weights.write_bytes(b"not a zip")
    res = dreach("evaluate", str(spec_path), "--weights", str(snn_weights), "--out", str(tmp_path / "e2"),
                 "--no-progress")
    assert res.returncode == 2 and "not a dreach sac agent (not a zip file)" in res.stderr


@needs_sb3
def test_a_users_agent_zip_in_the_out_dir_is_never_replaced(tmp_path):
    spec_path = write_spec(tmp_path / "s.yaml", sac_spec())
    out = tmp_path / "run"
    out.mkdir()
    (out / "agent.zip").write_bytes(b"mine")
    res = dreach("train", str(spec_path), "--out", str(out), "--no-progress")
    assert res.returncode == 2 and "agent.zip" in res.stderr
    assert (out / "agent.zip").read_bytes() == b"mine"


@needs_sb3
@pytest.mark.slow
def test_rl_compare_tiny_gives_one_table_for_every_controller(tmp_path):
    data = tiny_spec(seeds=[0, 1])
    data["comparison"] = {"dof": [1], "snn_train_targets": [1, 3], "workers": 1,
                          "agents": [{"kind": "sac", "budgets": [60, 120], "n_envs": 2,
                                      "hyper": {"learning_starts": 40, "batch_size": 16, "net_arch": [8]}},
                                     {"kind": "ppo", "budgets": [64, 128], "n_envs": 2,
                                      "hyper": {"n_steps": 32, "batch_size": 32, "net_arch": [8]}}]}
    spec_path, out, res, table = _rl_compare(tmp_path, data)
    assert table["controller"].tolist() == ["ik", "snn", "snn", "sac", "sac", "ppo", "ppo"]
    assert table[table.controller == "sac"]["env_steps"].tolist() == [60, 120]
    assert table[table.controller == "ppo"]["env_steps"].tolist() == [64, 128]
    snn = pd.read_csv(out / "targets.csv")
    assert (snn[snn.controller == "snn"]["env_steps"] > 0).all()
    assert (out / "comparison.png").stat().st_size > 1000
    at_goal = pd.read_csv(out / "goal_table.csv")  # every learner, each seed's cheapest cell at 95 %
    assert at_goal["controller"].tolist() == ["snn", "sac", "ppo"]
    assert at_goal["seeds"].tolist() == [2, 1, 1]  # the SNN's runs.seeds, the agents' comparison seeds
    assert list(pd.read_csv(out / "ratios.csv").columns)[:4] == ["dof", "snn", "agent", "form"]
    assert "1 DoF" in res.stdout.splitlines()[-2]
    again = dreach("rl-compare", str(spec_path), "--out", str(out))
    assert again.returncode == 2 and "--resume" in again.stderr
    resumed = dreach("rl-compare", str(spec_path), "--out", str(out), "--resume")
    assert resumed.returncode == 0, resumed.stderr
    assert "cells/" not in resumed.stderr  # every cell kept, none run again
    pd.testing.assert_frame_equal(pd.read_csv(out / "comparison.csv"), table)
    data["comparison"]["agents"][0]["budgets"] = [120, 60]
    spec_path.write_text(yaml.safe_dump(data))
    bad = dreach("rl-compare", str(spec_path), "--out", str(tmp_path / "bad"))
    assert bad.returncode == 2 and "comparison.agents[0].budgets: budgets must be distinct" in bad.stderr
    assert bad.stderr.count("\n") == 1


@pytest.mark.slow
def test_rl_compare_scores_the_snn_once_per_preset(tmp_path):
    """snn_presets: one SNN cell set per preset, labelled snn_<preset>, each the preset's own
    network (graded's rows differ from dreach's), and a headline clause per SNN."""
    data = tiny_spec(seeds=[0])
    data["evaluation"] = {**data["evaluation"], "targets": 2}
    data["comparison"] = {"dof": [1], "snn_train_targets": [1], "snn_presets": ["dreach", "graded"],
                          "baseline": False, "agents": []}
    spec_path, out, res, table = _rl_compare(tmp_path, data)
    assert table["controller"].tolist() == ["snn_dreach", "snn_graded"]
    assert (out / "cells/dof1_snn_graded_1.csv").exists() and (out / "cells/dof1_snn_dreach_1.csv").exists()
    rows = pd.read_csv(out / "targets.csv")
    a, b = (rows[rows.controller == c]["mean_dist_deg"].to_numpy() for c in ("snn_dreach", "snn_graded"))
    assert len(a) == len(b) == 2 and not np.allclose(a, b)
    assert res.stdout.splitlines()[-2].count("no RL agent in the comparison") == 2


def test_rl_vs_snn_experiment_parses():
    from dreach.spec import load_comparison

    spec, comp = load_comparison(ROOT / "experiments/rl_vs_snn.yaml")
    assert comp.dof == [1, 3, 6] and comp.snn_train_targets == [1, 3, 10]
    assert comp.seeds == [0, 1, 2] and spec.runs.seeds == [0, 1, 2] and comp.workers == 0
    assert [p.kind for p in comp.agents] == ["sac", "ppo"]
    for plan in comp.agents:  # at least 4 budgets over at least two decades from 1e3
        assert len(plan.budgets) >= 4 and plan.budgets[0] == 1000 and plan.budgets[-1] >= 100 * plan.budgets[0]
    spec, comp = load_comparison(ROOT / "experiments/rl_vs_snn_small.yaml")
    assert comp.dof == [1, 3] and comp.seeds == [0, 1] and spec.evaluation.targets == 10
    assert {p.kind: p.budgets for p in comp.agents} == {"sac": [1000, 3000], "ppo": [1000, 10000],
                                                        "sac_her": [1000, 3000]}
    # the graded SNN's companion run: the very targets, DoF, training targets and seeds, no agent
    full, full_comp = load_comparison(ROOT / "experiments/rl_vs_snn.yaml")
    graded, graded_comp = load_comparison(ROOT / "experiments/rl_vs_snn_graded.yaml")
    assert graded.network.preset == "graded" and graded_comp.agents == []
    for field in ("dataset", "evaluation", "runs", "robot"):
        assert getattr(graded, field) == getattr(full, field), field
    assert (graded_comp.dof, graded_comp.snn_train_targets) == (full_comp.dof, full_comp.snn_train_targets)


def test_the_her_comparison_parses_with_a_budget_search_for_every_agent():
    from dreach.spec import load_comparison

    spec, comp = load_comparison(ROOT / "experiments/rl_vs_snn_her.yaml")
    full, full_comp = load_comparison(ROOT / "experiments/rl_vs_snn.yaml")
    assert {p.kind for p in comp.agents} >= {"sac_her", "tqc_her", "td3_her", "sac_her_joint"}
    assert all(p.search_steps >= 2 for p in comp.agents) and comp.goal_reached_pct == 95
    assert comp.snn_presets == ["dreach", "graded_precise"]  # the paper's reproduction and the default
    for kind in ("sac_her", "sac_her_joint"):  # the best of each kind at every DoF
        assert sorted(d for p in comp.agents if p.kind == kind for d in p.dof) == comp.dof
    for field in ("dataset", "evaluation", "runs", "robot"):  # the very targets of the first run
        assert getattr(spec, field) == getattr(full, field), field
    assert (comp.dof, comp.snn_train_targets, comp.seeds) == (full_comp.dof, full_comp.snn_train_targets,
                                                              full_comp.seeds)


def test_the_6dof_companion_measures_the_best_agents_on_the_her_comparisons_targets():
    """Its agents' budgets start under the budget where rl_vs_snn_her.yaml found them at 95 %."""
    from dreach.spec import load_comparison

    spec, comp = load_comparison(ROOT / "experiments/rl_vs_snn_her_6dof.yaml")
    her, her_comp = load_comparison(ROOT / "experiments/rl_vs_snn_her.yaml")
    for field in ("dataset", "evaluation", "runs", "robot", "metrics"):
        assert getattr(spec, field) == getattr(her, field), field
    assert comp.dof == [6] and comp.seeds == her_comp.seeds and comp.snn_presets == her_comp.snn_presets
    assert comp.goal_reached_pct == her_comp.goal_reached_pct == 95
    plans = {p.kind: p for p in comp.agents}
    assert set(plans) == {"tqc_her", "td3_her_joint", "tqc_her_joint"}
    assert all(p.dof == [6] and p.search_steps >= 3 for p in plans.values())
    before = {p.kind: p.budgets for p in her_comp.plans_at(6)}
    for kind in ("tqc_her", "td3_her_joint"):  # now below the smallest budget scored there
        assert plans[kind].budgets[0] < before[kind][0]
    assert plans["tqc_her_joint"].budgets[0] == 1000  # = learning_starts: no update yet


@needs_sb3
@pytest.mark.slow
def test_the_cut_down_comparison_runs_and_her_learns_one_joint_to_95_percent(tmp_path):
    """experiments/rl_vs_snn_small.yaml as shipped, through the CLI: every cell, the tables at the
    goal, and SAC + HER learning 1 DoF of the UR5 to >= 95 % of the test targets by the full rule
    (5 deg held 100 cycles) on both seeds within 3000 environment steps."""
    out = tmp_path / "small"
    # ~1 min of wall time on a free machine, several on a shared one
    res = dreach("rl-compare", str(ROOT / "experiments/rl_vs_snn_small.yaml"), "--out", str(out), timeout=1800)
    assert res.returncode == 0, res.stderr
    table = pd.read_csv(out / "comparison.csv")
    cells = set(zip(table.controller, table.dof, table.budget_steps.fillna(table.train_targets)))
    for dof in (1, 3):
        assert {("snn", dof, 1), ("snn", dof, 3), ("ppo", dof, 1000), ("ppo", dof, 10000)} <= cells
        assert ((table.controller == "ik") & (table.dof == dof)).sum() == 1
    assert {("sac", 1, 1000), ("sac", 1, 3000), ("sac_her", 1, 1000), ("sac_her", 1, 3000)} <= cells
    assert (table["runs"][table.controller != "ik"] == 2).all() and (table["targets"] == 10).all()
    goal = pd.read_csv(out / "goal_table.csv").set_index(["controller", "dof"])
    her = goal.loc[("sac_her", 1)]
    assert her["seeds_at_goal"] == her["seeds"] == 2 and her["reached_pct"] >= 95.0
    assert 1000 < her["env_steps"] <= 3000  # never at 1000 = learning_starts, before any update
    assert her["ee_pos_median_mm"] < 20.0
    ratios = pd.read_csv(out / "ratios.csv")
    one = ratios[(ratios.dof == 1) & (ratios.form == "whole arm")].iloc[0]  # the fewest steps of all
    assert one["agent_env_steps"] <= her["env_steps"]  # agents at 95 %: SAC + HER or fewer
    # the CSV holds 6 decimals
    assert one["ratio"] == pytest.approx(goal.loc[("snn", 1), "env_steps"] / one["agent_env_steps"], rel=1e-4)
    timing = json.loads((out / "timing.json").read_text())
    assert {"snn", "ik", "sac", "ppo", "sac_her"} <= set(timing["parts"])


def comparison_spec(tmp_path, name="c.yaml", **comparison):
    data = tiny_spec(seeds=[0, 1])
    data["evaluation"] = {**data["evaluation"], "targets": 2}
    data["comparison"] = {"dof": [1], "snn_train_targets": [1], "seeds": [0, 1], "workers": 1,
                          "agents": [{"kind": "sac", "budgets": [60, 120], "n_envs": 2,
                                      "hyper": {"learning_starts": 40, "batch_size": 16, "net_arch": [8]}}],
                          **comparison}
    data["comparison"] = {k: v for k, v in data["comparison"].items() if v is not None}  # None: left out
    path = tmp_path / name
    path.write_text(yaml.safe_dump(data))
    return path


def test_comparison_seeds_seed_and_workers_are_checked_in_one_line(tmp_path, cli):
    from dreach.spec import load_comparison

    assert load_comparison(comparison_spec(tmp_path))[1].seeds == [0, 1]
    short = load_comparison(comparison_spec(tmp_path, seeds=None, seed=3))[1]
    assert short.seeds == [3] and short.seed is None
    # seed: N and seeds: [N] are the same run (one output dir resumes the other); workers is not in it
    same = [load_comparison(comparison_spec(tmp_path, seeds=[3], workers=w))[1].sha_json() for w in (1, 2)]
    assert same == [short.sha_json()] * 2
    both = comparison_spec(tmp_path, seed=0)
    with pytest.raises(SpecError) as exc:
        load_comparison(both)
    assert str(exc.value) == (f"{both}: comparison.seed: given beside seeds; give one "
                              "(seed: N is short for seeds: [N])")
    code, out, err = cli("rl-compare", str(both), "--out", str(tmp_path / "o"))
    assert code == 2 and err.count("\n") == 1 and "comparison.seed: given beside seeds" in err
    assert not (tmp_path / "o").exists()
    for bad, want in (({"seeds": [0, 0]}, "comparison.seeds: seeds must be distinct integers"),
                      ({"seeds": []}, "comparison.seeds: "), ({"seeds": [-1]}, "comparison.seeds: "),
                      ({"workers": -1}, "comparison.workers: ")):
        path = comparison_spec(tmp_path, **bad)
        code, _, err = cli("rl-compare", str(path), "--out", str(tmp_path / "o"))
        assert code == 2 and err.count("\n") == 1 and want in err, err


def test_rl_compare_reads_its_spec_once(tmp_path, cli, monkeypatch):
    """The command loads the comparison once: for the default output dir and for the run (the IK
    alone here, so no agent is needed)."""
    from dreach.spec import comparison

    data = yaml.safe_load(comparison_spec(tmp_path, agents=[], snn_train_targets=[]).read_text())
    data["output"] = {**data.get("output", {}), "dir": str(tmp_path / "default_out")}
    path = tmp_path / "ik_only.yaml"
    path.write_text(yaml.safe_dump(data))
    reads, real = [], comparison.read_input

    def counted(p, *args, **kw):
        reads.append(Path(p))
        return real(p, *args, **kw)

    monkeypatch.setattr(comparison, "read_input", counted)
    code, out, err = cli("rl-compare", str(path), "--no-progress")
    assert code == 0, err
    assert reads == [path]
    assert (tmp_path / "default_out" / "comparison.csv").exists()  # the spec's output.dir


def test_cell_table_gives_the_mean_and_sd_over_seeds_of_each_seeds_metrics():
    from dreach.agents.rl_compare import CELL_COLUMNS, COST_COLUMNS, cell_table, cost_table

    def rows(controller, seed, reached, ee_mm, env_steps, budget=np.nan, k=np.nan):
        n = len(reached)
        return pd.DataFrame({"controller": controller, "dof": 1, "train_targets": k, "budget_steps": budget,
                             "seed": seed, "reached": reached, "mean_dist_deg": [1.0] * n,
                             "sigma_deg": [0.0] * n, "ee_pos_err_mm": ee_mm,
                             "steps_to_reach": [100.0 if r else np.nan for r in reached],
                             "env_steps": env_steps, "cpu_s": 2.0 * (seed + 1)})

    frame = pd.concat([
        rows("ik", 0, [True] * 4, [0.0, 0.0, 0.0, 0.0], 0),
        rows("snn", 0, [True, True, False, False], [10.0, 20.0, 30.0, 40.0], 100, k=1),  # 50 %, median 25
        rows("snn", 1, [True, True, True, False], [10.0, 10.0, 50.0, 90.0], 200, k=1),  # 75 %, median 30
        rows("snn", 2, [True] * 4, [1.0, 2.0, 4.0, 800.0], 600, k=1),  # 100 %, median 3
        rows("sac", 0, [False] * 4, [5.0, 5.0, 5.0, 5.0], 1000, budget=1000),
        rows("sac", 1, [True, False, False, False], [1.0, 3.0, 5.0, 7.0], 1000, budget=1000),
    ], ignore_index=True)
    table = cell_table(frame).set_index("controller")
    assert list(cell_table(frame).columns) == CELL_COLUMNS
    snn, sac, ik = table.loc["snn"], table.loc["sac"], table.loc["ik"]
    assert (snn["runs"], snn["targets"], sac["runs"], ik["runs"]) == (3, 4, 2, 1)
    assert snn["reached_pct"] == pytest.approx((50 + 75 + 100) / 3)
    assert snn["reached_pct_sd"] == pytest.approx(25.0)  # deviations -25, 0, 25: sqrt(1250 / 2)
    assert snn["ee_pos_median_mm"] == pytest.approx((25 + 30 + 3) / 3)
    m = (25 + 30 + 3) / 3
    assert snn["ee_pos_median_mm_sd"] == pytest.approx(np.sqrt(((25 - m) ** 2 + (30 - m) ** 2 + (3 - m) ** 2) / 2))
    assert snn["env_steps"] == pytest.approx(300.0) and snn["env_steps_sd"] == pytest.approx(np.sqrt(70000.0))
    assert snn["steps_to_reach"] == pytest.approx(100.0)
    assert sac["reached_pct"] == pytest.approx(12.5) and sac["reached_pct_sd"] == pytest.approx(np.sqrt(2 * 12.5**2))
    assert sac["ee_pos_median_mm"] == pytest.approx(4.5) and sac["env_steps_sd"] == 0.0
    assert sac["steps_to_reach"] == pytest.approx(100.0)  # the seed that reached none is left out
    assert np.isnan(ik["reached_pct_sd"]) and np.isnan(ik["env_steps_sd"])  # one seed: no SD
    assert "cpu_s" not in CELL_COLUMNS  # a measurement: costs.csv holds it, per cell and seed
    costs = cost_table(frame)
    assert list(costs.columns) == COST_COLUMNS
    assert list(zip(costs["controller"], costs["seed"])) == [
        ("ik", 0), ("snn", 0), ("snn", 1), ("snn", 2), ("sac", 0), ("sac", 1)]  # the rows' order
    assert costs["cpu_s"].tolist() == [2.0, 2.0, 4.0, 6.0, 2.0, 4.0]
    assert costs["env_steps"].tolist() == [0, 100, 200, 600, 1000, 1000]
    assert costs["budget_steps"].isna().tolist() == [True] * 4 + [False] * 2


@needs_sb3
@pytest.mark.slow
def test_rl_compare_keeps_cells_per_seed_and_resume_runs_only_the_missing_seed(tmp_path):
    from dreach.agents.rl_compare import run_comparison

    path, out = comparison_spec(tmp_path), tmp_path / "cmp"
    first: list[str] = []
    table, _ = run_comparison(path, out, log=first.append)
    cells = sorted(p.name for p in (out / "cells").iterdir())
    assert cells == ["dof1_ik_0.csv", "dof1_sac_120_s0.csv", "dof1_sac_120_s1.csv", "dof1_sac_60_s0.csv",
                     "dof1_sac_60_s1.csv", "dof1_snn_1.csv"]
    assert set(pd.read_csv(out / "cells/dof1_sac_60_s1.csv")["seed"]) == {1}
    sac = table[table.controller == "sac"]
    assert sac["runs"].tolist() == [2, 2] and sac["env_steps"].tolist() == [60, 120]
    assert {"reached_pct_sd", "ee_pos_median_mm_sd", "env_steps_sd"} <= set(table.columns)
    assert sum(line.startswith("  job sac 1 DoF seed ") for line in first) == 2
    timing = json.loads((out / "timing.json").read_text())
    assert set(timing["parts"]) == {"snn", "ik", "sac", "other"} and len(timing["jobs"]) == 2
    assert sum(p["share_pct"] for p in timing["parts"].values()) == pytest.approx(100.0, abs=0.1)
    assert all(j["wall_s"] > 0 and j["cpu_s"] > 0 for j in timing["jobs"])
    assert "timing.json" in json.loads((out / "manifest.json").read_text())["files"]
    kept = pd.read_csv(out / "cells/dof1_sac_60_s0.csv")
    # as if stopped while seed 1 learned, with seed 0's last cell lost too
    for name in ("dof1_sac_60_s1.csv", "dof1_sac_120_s1.csv", "dof1_sac_120_s0.csv"):
        (out / "cells" / name).unlink()
    again: list[str] = []
    resumed, _ = run_comparison(path, out, resume=True, log=again.append)
    assert sorted(line.split(":")[0] for line in again if line.startswith("  job ")) == [
        "  job sac 1 DoF seed 0", "  job sac 1 DoF seed 1"]
    assert "seed 0: learned 120 env steps, scored at 1 budget:" in "\n".join(again)
    assert sorted(line.split(":")[0] for line in again if line.startswith("  cells/")) == [
        "  cells/dof1_sac_120_s0.csv", "  cells/dof1_sac_120_s1.csv", "  cells/dof1_sac_60_s1.csv"]
    pd.testing.assert_frame_equal(pd.read_csv(out / "cells/dof1_sac_60_s0.csv"), kept)  # not run again
    pd.testing.assert_frame_equal(resumed, table)
    assert len(json.loads((out / "timing.json").read_text())["jobs"]) == 2


RESULT_CSVS = ("targets.csv", "comparison.csv", "budget_to_goal.csv", "goal_table.csv", "ratios.csv")
COST_CSVS = ("costs.csv", "goal_costs.csv", "ratio_costs.csv")  # the measurements (CPU seconds)


def _same_costs_but_the_clock(a: Path, b: Path) -> None:
    """Two runs' cost files hold the same rows and every figure but the CPU seconds."""
    for name in COST_CSVS:
        x, y = pd.read_csv(a / name), pd.read_csv(b / name)
        keep = [c for c in x.columns if "cpu" not in c]
        assert list(x.columns) == list(y.columns) and len(keep) < len(x.columns), name
        pd.testing.assert_frame_equal(x[keep], y[keep])


@needs_sb3
@pytest.mark.slow
def test_two_fresh_comparisons_write_the_same_result_bytes_and_their_cpu_seconds_apart(tmp_path):
    """The IK, the SNN (2 seeds) and SAC (2 seeds, budgets 60 and 120) twice from one spec, the
    clock as it runs: every result CSV has the same bytes; the CPU seconds, which differ, are only
    in the cost files (per cell and seed; at the goal; the CPU ratio), which hold the rest alike."""
    from dreach.agents.rl_compare import run_comparison

    path = comparison_spec(tmp_path, goal_reached_pct=50.0)
    for name in ("a", "b"):
        run_comparison(path, tmp_path / name, log=lambda m: None)
    a, b = tmp_path / "a", tmp_path / "b"
    assert sorted(p.name for p in a.glob("*.csv")) == sorted(RESULT_CSVS + COST_CSVS)
    for name in RESULT_CSVS:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
        assert "cpu" not in (a / name).read_text().split("\n", 1)[0], name
    _same_costs_but_the_clock(a, b)
    costs = pd.read_csv(a / "costs.csv")
    assert list(dict.fromkeys(zip(costs["controller"], costs["seed"]))) == [
        ("ik", 0), ("snn", 0), ("snn", 1), ("sac", 0), ("sac", 1)]
    assert costs["budget_steps"].dropna().tolist() == [60, 120, 60, 120]
    learned = costs[costs["controller"] != "ik"]["cpu_s"]
    assert (learned > 0).all() and (costs[costs["controller"] == "ik"]["cpu_s"] == 0).all()
    rows = pd.read_csv(a / "targets.csv")  # each cell's env steps, per seed, as the rows give them
    per = rows.groupby(["controller", "seed", "budget_steps"], dropna=False, sort=False)["env_steps"].mean()
    assert per.tolist() == costs["env_steps"].tolist()
    # b as a run from before the cost files left it (CPU seconds in its result CSVs, no cost
    # files; its cells are the same): a resume rewrites its result files as a fresh run writes them
    from dreach.files.outdir import OutputDir
    from dreach.loop.results import write_csv

    old = OutputDir.attach(b)
    try:
        for name in ("targets.csv", "comparison.csv", "goal_table.csv", "ratios.csv"):
            write_csv(pd.read_csv(b / name).assign(cpu_s=1.5), old.path(name))
        old.discard_all(list(COST_CSVS))
    finally:
        old.release()
    assert "cpu_s" in (b / "targets.csv").read_text().split("\n", 1)[0]
    run_comparison(path, b, resume=True, log=lambda m: None)
    for name in RESULT_CSVS:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    _same_costs_but_the_clock(a, b)


@needs_sb3
@pytest.mark.slow
def test_a_stopped_and_resumed_comparison_with_a_bisection_gives_the_fresh_runs_bytes(tmp_path, monkeypatch):
    """SAC on 1 DoF, budgets 20 and 200 with a 2-round bisection, 4 test targets, goal 25 %: seed
    1 (its job first) walks 110, then 65; seed 0 reaches at 20 (no bisection). Stopped (an
    interrupt raised where a SIGINT can land) while seed 0 learns, or between two of seed 1's cell
    writes (before its second budget's, before its first midpoint's), then resumed: every result
    CSV has the bytes of an uninterrupted run, the clock running as it does (CPU seconds are
    measurements, in the cost files only, which hold the same rows)."""
    from dreach.agents import rl_compare
    from dreach.agents.rl_compare import run_comparison

    path = comparison_spec(tmp_path, seeds=[1, 0], snn_train_targets=[], baseline=False,
                           goal_reached_pct=25.0,
                           agents=[{"kind": "sac", "budgets": [20, 200], "n_envs": 2, "search_steps": 2,
                                    "hyper": {"learning_starts": 20, "batch_size": 16, "net_arch": [8]}}])
    data = yaml.safe_load(path.read_text())
    data["evaluation"]["targets"] = 4
    path.write_text(yaml.safe_dump(data))
    run_comparison(path, tmp_path / "fresh", log=lambda m: None)
    fresh = {name: (tmp_path / "fresh" / name).read_bytes() for name in RESULT_CSVS}
    rows = pd.read_csv(tmp_path / "fresh" / "targets.csv")
    assert list(dict.fromkeys(zip(rows["seed"], rows["budget_steps"]))) == [
        (1, 20), (1, 200), (1, 65), (1, 110), (0, 20), (0, 200)]  # the bisection ran, seed 1 only

    real_job, real_write = rl_compare.run_agent_job, rl_compare.write_csv
    stops = {"while seed 0 learns": ("job", 2), "before seed 1's 200": ("write", "dof1_sac_200_s1.csv"),
             "before seed 1's first midpoint": ("write", "dof1_sac_110_s1.csv")}
    for how, (where, which) in stops.items():
        calls = []

        def job(j, where=where, which=which, calls=calls):
            calls.append(j)
            if where == "job" and len(calls) == which:
                raise KeyboardInterrupt
            return real_job(j)

        def write(frame, target, where=where, which=which):
            if where == "write" and Path(target).name == which:
                raise KeyboardInterrupt
            real_write(frame, target)

        out = tmp_path / how.replace(" ", "_").replace("'", "")
        monkeypatch.setattr(rl_compare, "run_agent_job", job)
        monkeypatch.setattr(rl_compare, "write_csv", write)
        with pytest.raises(KeyboardInterrupt):
            run_comparison(path, out, log=lambda m: None)
        assert not (out / "targets.csv").exists(), how
        monkeypatch.setattr(rl_compare, "run_agent_job", real_job)
        monkeypatch.setattr(rl_compare, "write_csv", real_write)
        run_comparison(path, out, resume=True, log=lambda m: None)
        for name in RESULT_CSVS:
            assert (out / name).read_bytes() == fresh[name], (how, name)
        _same_costs_but_the_clock(out, tmp_path / "fresh")


@needs_sb3
@pytest.mark.slow
def test_rl_compare_rows_do_not_depend_on_the_worker_count(tmp_path):
    from dreach.agents.rl_compare import run_comparison

    agents = [{"kind": "sac", "budgets": [60, 120], "n_envs": 2,
               "hyper": {"learning_starts": 40, "batch_size": 16, "net_arch": [8]}},
              {"kind": "ppo", "budgets": [64], "n_envs": 2,
               "hyper": {"n_steps": 32, "batch_size": 32, "net_arch": [8]}}]
    rows, logs = {}, {}
    for workers in (1, 2):
        path = comparison_spec(tmp_path, f"w{workers}.yaml", workers=workers, snn_train_targets=[],
                               baseline=False, agents=agents)
        logs[workers] = []
        run_comparison(path, tmp_path / f"w{workers}", log=logs[workers].append)
        rows[workers] = pd.read_csv(tmp_path / f"w{workers}" / "targets.csv")
        assert json.loads((tmp_path / f"w{workers}" / "timing.json").read_text())["workers"] == workers
    assert "4 agent trainings in 2 processes" in "\n".join(logs[2])
    assert sorted(set(zip(rows[1]["controller"], rows[1]["seed"], rows[1]["budget_steps"]))) == [
        ("ppo", 0, 64), ("ppo", 1, 64), ("sac", 0, 60), ("sac", 0, 120), ("sac", 1, 60), ("sac", 1, 120)]
    pd.testing.assert_frame_equal(rows[1], rows[2])


@needs_sb3
@pytest.mark.slow
def test_a_signal_stops_learning_keeps_no_agent_and_says_to_start_again(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    spec_path = write_spec(tmp_path / "s.yaml", sac_spec(budget_steps=10**7))
    out = tmp_path / "run"
    proc = subprocess.Popen([sys.executable, "-m", "dreach.cli", "train", str(spec_path), "--out", str(out),
                             "--no-progress"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    deadline = time.monotonic() + 120
    while not (out / "manifest.json").exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    time.sleep(2.0)  # learning
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "start again with --overwrite" in err and "--resume" not in err
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["status"] == "interrupted" and not (out / "agent.zip").exists()
    assert 0 < json.loads((out / "learn.json").read_text())["env_steps"] < 10**7


@pytest.mark.parametrize(("hyper", "match"), [
    ({"gamma": 2.0}, "controller.hyper.gamma: 2.0; allowed: a finite number in 0-1 (default 0.98)"),
    ({"n_steps": 8}, "controller.hyper.n_steps: unknown for sac; allowed: batch_size, "),
    ({"buffer_size": 10**12}, "controller.hyper.buffer_size: 1000000000000 needs a 44703.5 GiB replay buffer"),
])
def test_an_agents_bad_hyper_parameters_are_one_line_naming_the_file(tmp_path, capsys, hyper, match):
    """train, run and validate refuse an agent's controller.hyper in one line naming the file, the
    field and what is allowed (train and run said no file), exit 2, before the output dir."""
    from tiny import refused, write_spec

    path = write_spec(tmp_path / "bad.yaml", sac_spec(hyper=hyper))
    for command in ("train", "run", "validate"):
        out = ("--out", str(tmp_path / "out")) if command != "validate" else ()
        line = refused(capsys, command, str(path), *out, match=match)
        assert line.startswith(f"error: {path}: controller.hyper."), (command, line)
        assert not (tmp_path / "out").exists(), command


def test_an_agent_run_refuses_realtime_pacing_in_one_line(tmp_path):
    """realtime=True (--realtime) paces the networks' cycles; an agent's run says so instead of
    ignoring it, in the Python API's words."""
    spec = dr.load_spec(sac_spec())
    with pytest.raises(SpecError, match=r"controller.kind: sac: realtime=True .*drop realtime=True\)"):
        dr.run(spec, tmp_path / "out", realtime=True)
    assert not (tmp_path / "out").exists()


@needs_sb3
def test_learning_leaves_no_sb3_folder_in_the_temp_dir(tmp_path, monkeypatch):
    """SB3's default logger (verbose 0) makes an empty tempdir/SB3-<date> folder per learn();
    each model gets a logger with no outputs instead, so nothing is written outside the out dir."""
    import tempfile

    from dreach.agents.rl import learn
    from dreach.loop.build import load_targets

    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))  # this test's own temp dir
    assert tempfile.gettempdir() == str(tmp_path)
    spec = dr.load_spec(sac_spec(budget_steps=100, hyper={"learning_starts": 40, "batch_size": 16,
                                                          "net_arch": [8]}))
    res = learn(spec, load_targets(spec, "train"))
    ppo = dr.load_spec(tiny_spec(seeds=[0], controller={"kind": "ppo", "budget_steps": 64, "n_envs": 2,
                                                         "hyper": {"n_steps": 32, "batch_size": 32}}))
    learn(ppo, load_targets(ppo, "train"))
    assert res.env_steps == 100
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith("SB3-")] == []


def _proc_text(*parts) -> str:
    """A /proc file's text, or "" once the process is gone."""
    try:
        return Path("/proc", *map(str, parts)).read_text(errors="replace")
    except OSError:
        return ""


def _children(pid: int) -> set[int]:
    """The live child processes of ``pid`` (Linux /proc)."""
    return {int(x) for x in _proc_text(pid, "task", pid, "children").split()}


@needs_sb3
@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/task").exists(), reason="needs Linux /proc to list children")
def test_a_signal_to_a_parallel_comparison_ends_its_workers(tmp_path):
    """SIGINT while two spawned workers learn: the command exits 130 and leaves no worker running."""
    import os
    import signal
    import subprocess
    import sys
    import time

    path = comparison_spec(tmp_path, workers=2, snn_train_targets=[], baseline=False,
                           agents=[{"kind": "sac", "budgets": [10**7], "n_envs": 1,
                                    "hyper": {"learning_starts": 10, "batch_size": 16, "net_arch": [8]}}])
    proc = subprocess.Popen([sys.executable, "-m", "dreach.cli", "rl-compare", str(path), "--out",
                             str(tmp_path / "o")], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 180
    workers: set[int] = set()
    while time.monotonic() < deadline and proc.poll() is None:
        workers = {c for c in _children(proc.pid) if "spawn_main" in _proc_text(c, "cmdline")}
        if len(workers) >= 2:
            break
        time.sleep(0.2)
    assert len(workers) >= 2, proc.communicate(timeout=60)
    time.sleep(3.0)  # the workers import torch and start learning
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    gone_by = time.monotonic() + 20
    alive = set(workers)
    while alive and time.monotonic() < gone_by:
        for pid in list(alive):
            stat = _proc_text(pid, "stat")  # "" once reaped; state "Z" while a zombie
            if not stat or stat.split(")")[-1].split()[0] == "Z":
                alive.discard(pid)
        time.sleep(0.2)
    for pid in alive:  # (so that a failure leaves nothing behind either)
        os.kill(pid, signal.SIGKILL)
    assert not alive, f"workers {sorted(alive)} still running after the command exited"


def test_the_budget_search_bisects_between_the_bracketing_budgets_of_one_learning_run(monkeypatch):
    """A stand-in agent reaches every target from step ``first`` on: the bisection scores the
    grid, then midpoints of the bracket, and each seed's budget to the goal is the smallest
    scored at it; their mean and SD over the seeds."""
    from dreach.agents import budget_search
    from dreach.agents.rl import LearnResult, Snapshot
    from dreach.spec import AgentPlan

    learned = []

    def fake_learn(spec, train, snapshots=()):
        learned.append(tuple(snapshots))
        return LearnResult(None, max(snapshots), 0.0, 0.0, pd.DataFrame(),
                           [Snapshot(b, b / 1000.0, str(b).encode()) for b in snapshots])

    first = {0: 170, 1: 260}
    seed_now = {}

    def fake_score(spec, model, test):
        b = int(model)
        return pd.DataFrame({"reached": [b >= first[seed_now["s"]]] * 4, "seed": seed_now["s"],
                             "controller": "sac", "dof": 1})

    monkeypatch.setattr(budget_search, "learn", fake_learn)
    monkeypatch.setattr(budget_search, "score_agent", fake_score)
    monkeypatch.setattr(budget_search, "load_agent", lambda spec, raw: raw.decode())
    spec = dr.load_spec(sac_spec())
    plan = AgentPlan(kind="sac", budgets=[100, 300, 500], search_steps=2)
    assert budget_search.search_budgets(plan.budgets, 2) == [150, 200, 250, 350, 400, 450]
    frames = []
    for seed in (0, 1):
        seed_now["s"] = seed
        got = []
        budget_search.agent_cells(spec, plan, seed, None, None, set(),
                               lambda b, rows, got=got: (got.append(b), frames.append(rows.assign(budget_steps=b))),
                               goal_pct=95.0)
        # the grid, then the bracket (100, 300): 200, then 150 (seed 0) or 250 (seed 1)
        assert got == ([100, 300, 500, 200, 150] if seed == 0 else [100, 300, 500, 200, 250])
    assert learned[0] == (100, 150, 200, 250, 300, 350, 400, 450, 500)  # one learning run each
    res = budget_search.budget_to_goal(pd.concat(frames), 95.0)
    assert res["budget_mean"].item() == pytest.approx((200 + 300) / 2)  # seed 1: 250 failed, 300 reached
    assert res["budget_sd"].item() == pytest.approx(np.std([200, 300], ddof=1))
    assert res["seeds_at_goal"].item() == 2
    # without a search (search_steps 0) only the grid is scored
    seed_now["s"] = 0
    got = []
    budget_search.agent_cells(spec, AgentPlan(kind="sac", budgets=[100, 300]), 0, None, None, set(),
                           lambda b, rows: got.append(b))
    assert got == [100, 300]

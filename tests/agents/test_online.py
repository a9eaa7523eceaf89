"""RL agents beside the network through a schedule that changes the arm (dreach.agents.online):
their rows come from the schedule's loop with the perturbation columns, are the same from the
same spec and seed (and after a stop and --resume), the online agent learns only from the
change on, and the spec's agents section is refused in one line where it does not fit."""

from __future__ import annotations

import json
import signal
import time

import numpy as np
import pandas as pd
import pytest
from rl_extra import needs_sb3
from tiny import dreach, refused, tiny_spec, write_spec

import dreach as api
from dreach.loop import train_phases
from dreach.loop.adaptation import adaptation
from dreach.loop.build import load_targets, make_arms
from dreach.loop.results import StepLog, target_columns
from dreach.spec import load_spec

pytestmark = needs_sb3

SAC_HER = {"kind": "sac_her", "budget_steps": 300,
           "hyper": {"learning_starts": 50, "buffer_size": 2000, "batch_size": 32, "net_arch": [8, 8]}}
PPO = {"kind": "ppo", "budget_steps": 256,
       "hyper": {"n_steps": 32, "batch_size": 32, "net_arch": [8, 8]}}
PHASES = ["learn", "reverse", "nominal"]


def agents_spec(*agents, **over) -> dict:
    """The tiny spec (1 DoF, reach 20 deg held 3 cycles, 40-cycle timeout) on one seed, learning
    120 cycles, then 120 with the motor reversed, then 80 nominal, with ``agents`` beside."""
    return tiny_spec(seeds=(5,), schedule=[
        {"name": "learn", "reward": "towards", "steps": 120},
        {"name": "reverse", "reward": "towards", "steps": 120,
         "perturb": [{"kind": "reverse", "joints": [0], "scope": "phase"}]},
        {"name": "nominal", "reward": "towards", "steps": 80}],
        agents=list(agents or (SAC_HER, PPO)), **over)


def _text(frame: pd.DataFrame) -> str:
    return frame.to_csv(index=False)


@pytest.fixture(scope="module")
def rows():
    """The agents' rows of one in-memory run."""
    res = api.run(agents_spec())
    return res.targets


def test_agent_rows_follow_the_schedule_with_the_perturbation_columns(rows):
    t = rows
    assert list(t.columns) == target_columns(True)
    for controller in ("sac_her_frozen", "sac_her_online", "ppo_frozen", "ppo_online"):
        mine = t[t.controller == controller]
        assert list(dict.fromkeys(mine.phase)) == PHASES, controller
        assert (mine.seed == 5).all()
        # every cycle of the schedule is some target's: the phases' lengths in cycles
        cycles = mine.groupby("phase", sort=False)["target_cycles"].sum().to_dict()
        assert cycles == {"learn": 120, "reverse": 120, "nominal": 80}, (controller, cycles)
        assert set(mine[mine.phase == "reverse"].perturb_kind) == {"reverse"}
        assert set(mine[mine.phase != "reverse"].perturb_kind) == {"none"}
    table = adaptation(t, PHASES, 20.0)
    assert {"sac_her_frozen", "sac_her_online", "ppo_frozen", "ppo_online", "snn", "snn_frozen",
            "ik"} <= set(table.controller)


def test_online_agent_before_the_change_is_the_frozen_agent(rows):
    """Frozen until the first change: the same rows as the frozen agent there, then its own."""
    t = rows.drop(columns="controller")
    for kind in ("sac_her", "ppo"):
        frozen, online = (t[(rows.controller == f"{kind}_{m}") & (rows.phase == "learn")]
                          for m in ("frozen", "online"))
        assert len(frozen) > 0 and _text(frozen) == _text(online), kind
        after = [_text(t[(rows.controller == f"{kind}_{m}") & (rows.phase != "learn")])
                 for m in ("frozen", "online")]
        assert after[0] != after[1], f"{kind}: learning online changed nothing"


def test_agent_rows_are_reproducible_from_spec_and_seed(rows):
    again = api.run(agents_spec()).targets
    assert _text(again) == _text(rows)


@pytest.mark.parametrize("agent", [SAC_HER, PPO], ids=["sac_her", "ppo"])
def test_online_weights_change_after_the_change_and_frozen_ones_do_not(agent):
    from dreach.agents.online import run_agent

    spec = load_spec(agents_spec(agent))
    targets = load_targets(spec, "train")
    arm = make_arms(spec, 1)[0]
    try:
        run = run_agent(spec, spec.agents[0], 5, arm, targets,
                        StepLog(enabled=False, target_columns=target_columns(True)))
    finally:
        arm.close()
    assert not run.result.interrupted
    assert run.online_env_steps == 200  # the reverse and nominal phases' cycles, learned online

    def same(a, b):
        return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)

    assert same(run.end["frozen"], run.learned)  # driven frozen: every parameter bit-identical
    assert same(run.at_change, run.learned)  # online, but frozen until the change
    changed = [k for k in run.learned if not np.array_equal(run.end["online"][k], run.learned[k])]
    actor = [k for k in run.learned if "critic" not in k and "value" not in k]
    assert set(changed) & set(actor), f"the online agent's policy did not learn: {changed}"


def test_phase_steps_bound_the_online_learning():
    from dreach.agents.online import _bound_steps

    spec = load_spec(agents_spec())
    assert _bound_steps(train_phases(spec)[1:], spec) == 201
    spec = load_spec(tiny_spec(seeds=(5,), schedule=[
        {"reward": "towards", "targets": 2},
        {"reward": "towards", "targets": 3, "perturb": [{"kind": "gain", "joints": [0], "value": 2}]}],
        agents=[SAC_HER]))
    assert _bound_steps(train_phases(spec)[1:], spec) == 3 * 40 + 1


@pytest.mark.parametrize("agents, over, match", [
    ([{"kind": "sac_her", "seeds": [9]}], {}, "agents[0].seeds: 9 is not a run seed"),
    ([{"kind": "sac_her_joint"}], {}, "agents[0].modes: online for sac_her_joint is not offered"),
    ([{"kind": "sac"}], {}, "agents[0].n_envs: online learning continues sac's replay buffer"),
    ([{"kind": "ppo", "reward": "sparse"}], {}, "agents[0].reward: sparse for ppo"),
    ([{"kind": "ppo"}, {"kind": "ppo"}], {}, "agents: kind ppo is given twice"),
    ([{"kind": "ppo", "modes": ["learn"]}], {}, "agents[0].modes"),
    ([{"kind": "ppo"}], {"schedule": [{"reward": "towards", "targets": 2}]},
     "agents: offered beside a schedule that changes the arm"),
    ([{"kind": "ppo", "hyper": {"gamma": 2.0}}], {}, "agents[0].hyper.gamma: 2.0"),
    ([{"kind": "sac_her", "hyper": {"n_steps": 8}}], {}, "agents[0].hyper.n_steps: unknown for sac_her"),
])
def test_agents_that_do_not_fit_are_refused_in_one_line(capsys, tmp_path, agents, over, match):
    data = agents_spec(*agents)
    data.update(over)
    path = write_spec(tmp_path / "bad.yaml", data)
    line = refused(capsys, "run", str(path), "--out", str(tmp_path / "out"), "--no-progress",
                   match=match)
    assert line.startswith(f"error: {path}: "), line  # the file and the field
    assert line.count(str(path)) == 1, line  # named once (one check, one prefix)
    assert not (tmp_path / "out").exists()  # refused before the output dir is touched
    assert refused(capsys, "validate", str(path), match=match) == line  # validate: the same check


def test_the_python_api_names_the_source_of_agents_that_do_not_fit(tmp_path):
    """dreach.run refuses an agent's hyper-parameters in the CLI's line: the spec's source (the
    file, ``<dict>``, ``ExperimentSpec``), the field, the value and what is allowed; nothing
    written."""
    from dreach.exceptions import SpecError

    data = agents_spec({"kind": "ppo", "hyper": {"gamma": 2.0}})
    path = write_spec(tmp_path / "bad.yaml", data)
    for spec, source in ((path, str(path)), (str(path), str(path)), (data, "<dict>"),
                         (load_spec(data), "ExperimentSpec")):
        with pytest.raises(SpecError) as err:
            api.run(spec, tmp_path / "out")
        line = str(err.value)
        assert line.startswith(f"{source}: agents[0].hyper.gamma: 2.0"), line
        assert "allowed" in line and "\n" not in line and line.count(source) == 1, line
        assert not (tmp_path / "out").exists()


def test_one_check_of_an_agent_controller_and_the_agents_section_names_the_source():
    """check_spec_agents, what run, train, evaluate and validate call: an RL controller's
    hyper-parameters and the agents section's, one line after the source; a spec that fits
    passes (the network alone, an agent controller, agents beside the network)."""
    from dreach.agents.online import check_spec_agents
    from dreach.exceptions import SpecError

    bad_controller = load_spec(tiny_spec(controller={"kind": "ppo", "hyper": {"gamma": 2.0}}))
    bad_agents = load_spec(agents_spec({"kind": "ppo", "hyper": {"gamma": 2.0}}))
    for spec, field in ((bad_controller, "controller"), (bad_agents, "agents[0]")):
        with pytest.raises(SpecError) as err:
            check_spec_agents(spec, "a/b.yaml", extra=False)
        assert str(err.value).startswith(f"a/b.yaml: {field}.hyper.gamma: 2.0; allowed: "), err.value
        assert "\n" not in str(err.value) and str(err.value).count("a/b.yaml") == 1
    for data in (tiny_spec(), tiny_spec(controller={"kind": "ppo"}), agents_spec({"kind": "ppo"})):
        assert check_spec_agents(load_spec(data), "a/b.yaml") is None


@pytest.mark.slow
@pytest.mark.parametrize("how", ["SIGINT", "SIGKILL"])
def test_a_stop_inside_an_agent_stage_resumes_to_the_same_bytes(tmp_path, how):
    """A stop as the online learning starts (SIGINT: the run stops and says --resume; SIGKILL: it
    dies) and --resume give the bytes of an uninterrupted run: the agent stage runs again."""
    spec = write_spec(tmp_path / "agents.yaml", agents_spec(SAC_HER))
    ref = dreach("run", str(spec), "--out", str(tmp_path / "ref"), "--no-progress")
    assert ref.returncode == 0, ref.stderr
    sig = int(getattr(signal, how))
    prelude = ("import os\nfrom dreach.agents import online\norig = online._bound_steps\n"
               f"def patched(*a, **k):\n    os.kill(os.getpid(), {sig})\n    return orig(*a, **k)\n"
               "online._bound_steps = patched\n")
    out = tmp_path / "out"
    stopped = dreach("run", str(spec), "--out", str(out), "--no-progress", prelude=prelude)
    assert stopped.returncode in (128 + sig, -sig), stopped.stderr
    resumed = dreach("run", str(spec), "--out", str(out), "--no-progress", "--resume")
    assert resumed.returncode == 0, resumed.stderr
    for name in ("targets.csv", "adaptation.csv", "weights.npz"):
        assert (out / name).read_bytes() == (tmp_path / "ref" / name).read_bytes(), name


def test_an_agent_stage_shows_its_progress_and_records_its_learning_cost(rows, tmp_path,
                                                                         monkeypatch):
    """``dreach run`` with progress: a bar while the agent learns (its env steps of the budget)
    and one per mode; the manifest's stage_costs hold the agent stage's learning CPU and wall
    seconds and env steps beside the stage's own; the rows are those of a run without bars."""
    from dreach.agents import online
    from dreach.runs import experiment, stages

    bars: dict[str, dict] = {}

    def progress(total, label, unit="targets"):
        bar = bars.setdefault(label, {"total": total, "unit": unit, "done": [], "closed": False})

        def on_step(n_done, step):
            bar["done"].append(n_done)

        def close():
            bar["closed"] = True
        return on_step, close

    monkeypatch.setattr(stages, "_progress", progress)
    spec = load_spec(write_spec(tmp_path / "agents.yaml", agents_spec(PPO)))
    t0 = time.process_time()
    experiment.run(spec, tmp_path / "out", show_progress=True,
                   extra_stages=online.agent_stages(spec))
    cpu = time.process_time() - t0
    learning = bars["ppo_seed5 learning"]
    assert learning["unit"] == "env steps" and learning["total"] == PPO["budget_steps"]
    assert learning["done"] == sorted(learning["done"]) and learning["done"][-1] >= 256
    for mode in ("frozen", "online"):
        bar = bars[f"ppo_seed5 {mode}"]
        assert bar["unit"] == "targets" and len(bar["done"]) >= 300, mode  # one call a cycle
    assert all(b["closed"] for b in bars.values())
    assert {"train", "frozen", "ik_schedule"} <= set(bars)  # the network stages' bars as before
    manifest = json.loads((tmp_path / "out" / "manifest.json").read_text())
    costs = {c["stage"]: c for c in manifest["stage_costs"]}
    assert list(costs)[-1] == "ppo_seed5" and {"train", "frozen"} <= set(costs)
    agent = costs["ppo_seed5"]
    assert agent["learn_env_steps"] == learning["done"][-1]
    assert 0 < agent["learn_cpu_s"] <= agent["cpu_s"] <= cpu
    assert 0 < agent["learn_wall_s"] <= agent["wall_s"] <= manifest["wall_s"]
    assert agent["online_env_steps"] > 0
    mine = pd.read_csv(tmp_path / "out" / "targets.csv")
    for controller in ("ppo_frozen", "ppo_online"):
        assert _text(mine[mine.controller == controller]) == _text(
            rows[rows.controller == controller]), controller

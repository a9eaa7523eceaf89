"""A comparison spec's bad input names the file and the ``comparison.`` field (``comparison.dof:
[0]`` once said ``<dict>: robot.dof``, ``snn_train_targets: [0]`` ``<dict>: schedule[0].targets``)."""

from __future__ import annotations

import pytest
from rl_extra import needs_sb3
from tiny import run_cli, tiny_spec, write_spec

from dreach.agents.rl_compare import load_comparison
from dreach.exceptions import SpecError


@pytest.mark.parametrize(("robot", "comparison", "pattern"), [
    (None, {"dof": [0]}, r"comparison.dof\[0\]: Input should be greater than or equal to 1 \(got 0\)"),
    (None, {"dof": [1], "snn_train_targets": [0]},
     r"comparison.snn_train_targets\[0\]: Input should be greater than 0 \(got 0\)"),
    ({"kind": "urdf", "name": "panda", "dof": 1}, {"dof": [1, 8]},
     r"comparison.dof\[1\]: 8: robot: dof 8 is out of range for panda; allowed: 1-7"),
    (None, {"dof": [1], "agents": [{"kind": "sac_her", "dof": [3], "budgets": [10]}]},
     r"comparison.agents\[0\].dof: \[3\] not in comparison.dof \[1\]"),
    (None, {"dof": [1, 3], "agents": [{"kind": "sac_her", "budgets": [10]},
                                      {"kind": "sac_her", "dof": [3], "budgets": [20]}]},
     r"comparison.agents\[1\]: sac_her at \[3\] DoF twice; allowed: one plan per kind and DoF"),
    (None, {"dof": [1], "agents": [{"kind": "sac_her", "budgets": [10], "episode_steps": 0}]},
     r"comparison.agents\[0\].episode_steps: Input should be greater than or equal to 1 \(got 0\)"),
    (None, {"dof": [1], "agents": [{"kind": "sac_her", "budgets": [10]},
                                   {"kind": "sac", "budgets": [10], "episode_steps": 20}]},
     r"comparison.agents\[1\].episode_steps: 20 for sac, which does not use it \(its episode is a target, "
     r"ended by the reach rules\); allowed: only with a goal-conditioned kind \(sac_her, td3_her, tqc_her, "
     r"sac_her_joint, td3_her_joint, tqc_her_joint\)"),
    (None, {"dof": [1], "snn_presets": ["dreach", "dreach"]},
     r"comparison.snn_presets: snn_presets must be distinct presets \(got \['dreach', 'dreach'\]\)"),
    ({"kind": "ur5", "dof": 1}, {"dof": [1], "snn_presets": ["dreach", "graded"], "network": {"wta_weight_pa": -20.0}},
     r"comparison.snn_presets: the spec's network section sets fields beyond its preset; .*"),
])
def test_comparison_errors_name_the_file_and_the_comparison_field(tmp_path, capsys, robot, comparison, pattern):
    data = tiny_spec(seeds=[0], **({"robot": robot} if robot else {}))
    comparison = dict(comparison)
    if "network" in comparison:  # a network section beside the comparison
        data["network"] = {**data["network"], **comparison.pop("network")}
    data["comparison"] = {"agents": [], **comparison}
    path = write_spec(tmp_path / "c.yaml", data)
    with pytest.raises(SpecError, match=rf"^{path}: {pattern}$"):
        load_comparison(path)
    code, _, err = run_cli(capsys, "rl-compare", str(path), "--out", str(tmp_path / "out"))
    assert code == 2 and err.count("\n") == 1 and f"{path}: comparison." in err, err
    assert "<dict>" not in err


def test_snn_presets_give_each_preset_its_own_network_and_plans_set_the_controller(tmp_path):
    """With ``snn_presets`` each SNN spec is the spec loaded with that preset (its network and
    loop, nothing of the other's); a plan's episode_steps and observe_error reach the controller
    section, and plans_at picks a plan's DoFs."""
    from dreach import load_spec
    from dreach.agents.budget_search import agent_spec
    from dreach.spec.comparison import snn_specs

    data = tiny_spec(seeds=[0])
    data["comparison"] = {"dof": [1, 2], "snn_presets": ["dreach", "graded_precise"], "agents": [
        {"kind": "sac_her", "dof": [2], "budgets": [10], "episode_steps": 20},
        {"kind": "sac", "budgets": [10], "observe_error": True}]}
    spec, comp = load_comparison(write_spec(tmp_path / "c.yaml", data))
    specs = snn_specs(spec, comp)
    assert list(specs) == ["snn_dreach", "snn_graded_precise"]
    assert specs["snn_dreach"] == spec
    alone = {k: v for k, v in data.items() if k != "comparison"}
    want = load_spec({**alone, "network": {"preset": "graded_precise"}}, base_dir=tmp_path)
    assert specs["snn_graded_precise"] == want and want.network.graded_state is not None
    assert [p.kind for p in comp.plans_at(1)] == ["sac"] and [p.kind for p in comp.plans_at(2)] == ["sac_her", "sac"]
    her = agent_spec(spec, comp.agents[0], 3, 10).controller
    assert (her.kind, her.episode_steps, her.seed, her.budget_steps) == ("sac_her", 20, 3, 10)
    assert agent_spec(spec, comp.agents[1], 0, 10).controller.observe_error is True
    assert agent_spec(spec, comp.agents[0], 0, 10).controller.observe_error is False  # the default
    assert snn_specs(spec, comp.model_copy(update={"snn_presets": None})) == {"snn": spec}


BAD_PLANS = [
    ({"kind": "sac", "budgets": [10], "hyper": {"gamma": 2.0}},
     r"comparison.agents\[1\].hyper.gamma: 2.0; allowed: a finite number in 0-1 \(default 0.98\)"),
    ({"kind": "sac", "budgets": [10], "hyper": {"n_steps": 4}},
     r"comparison.agents\[1\].hyper.n_steps: unknown for sac; allowed: batch_size, .*"),
    ({"kind": "sac", "budgets": [10], "reward": "sparse"},
     r"comparison.agents\[1\].reward: sparse for sac; allowed: towards, dense .*"),
    ({"kind": "sac_her", "budgets": [10], "observe_error": True, "dof": [2]},
     r"comparison.agents\[1\].observe_error: true for sac_her; allowed: false .*"),
]


@needs_sb3
@pytest.mark.parametrize(("plan", "pattern"), BAD_PLANS)
def test_a_plans_controller_errors_name_the_file_and_the_plans_field(tmp_path, capsys, plan, pattern):
    """A plan's hyper-parameters and controller fields, checked before anything runs, are refused
    in one line naming the file and ``comparison.agents[i]``'s field (the second plan here; at a
    DoF of its own too), from the Python API and the CLI; nothing written."""
    from dreach.agents.rl_compare import run_comparison

    data = tiny_spec(seeds=[0])
    data["comparison"] = {"dof": [1, 2], "snn_train_targets": [],
                          "agents": [{"kind": "ppo", "budgets": [10]}, plan]}
    path = write_spec(tmp_path / "c.yaml", data)
    with pytest.raises(SpecError, match=rf"^{path}: {pattern}$"):
        run_comparison(path, tmp_path / "out", log=lambda m: None)
    code, _, err = run_cli(capsys, "rl-compare", str(path), "--out", str(tmp_path / "out"))
    assert code == 2 and err.count("\n") == 1 and "<dict>" not in err and "Traceback" not in err, err
    assert err.startswith(f"error: {path}: comparison.agents[1].")
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(("plan", "pattern"), BAD_PLANS)
def test_validate_checks_the_plans_controllers_as_rl_compare_does(tmp_path, capsys, plan, pattern):
    """``dreach validate`` refuses a plan's controller that rl-compare's start refuses, in the same
    one line (file, ``comparison.agents[i]``'s field, what is allowed), exit 2; the stable-baselines3
    extra is not needed to check a spec. A spec with good plans still validates."""
    import re

    data = tiny_spec(seeds=[0])
    data["comparison"] = {"dof": [1, 2], "snn_train_targets": [],
                          "agents": [{"kind": "ppo", "budgets": [10]}, plan]}
    path = write_spec(tmp_path / "c.yaml", data)
    code, out, err = run_cli(capsys, "validate", str(path))
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err and out == "", err
    assert re.fullmatch(rf"error: {re.escape(str(path))}: {pattern}\n", err), err
    data["comparison"]["agents"] = data["comparison"]["agents"][:1]
    code, out, err = run_cli(capsys, "validate", str(write_spec(tmp_path / "good.yaml", data)))
    assert code == 0 and "comparison:" in out, err

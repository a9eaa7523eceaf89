"""The goal-conditioned agents (HER on the goal view of the env, whole arm and per joint): HER's
relabelled reward against the paper's reach rule computed here, the per-joint agent's rows from
the same loop as every controller's, the agent file of every kind, and one HER agent learning."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest
from rl_extra import HAVE_SB3, assert_same_target_rows, needs_sb3  # noqa: F401
from tiny import tiny_spec

import dreach as dr
from dreach.exceptions import SpecError

if HAVE_SB3:
    import torch

SMALL = {"learning_starts": 60, "batch_size": 32, "net_arch": [16, 16], "buffer_size": 5000}


def goal_spec(kind="sac_her", dof=1, budget=200, **controller) -> dict:
    ctl = {"kind": kind, "budget_steps": budget, "episode_steps": 10, "hyper": dict(SMALL), **controller}
    return tiny_spec(seeds=[0], robot={"kind": "ur5", "dof": dof}, controller=ctl)


def test_goal_kinds_default_to_the_sparse_reward_and_refuse_what_her_cannot_relabel():
    spec = dr.load_spec(goal_spec())
    assert spec.controller.reward == "sparse" and spec.controller.episode_steps == 10
    assert dr.load_spec(tiny_spec(controller={"kind": "sac"})).controller.reward == "dense"
    with pytest.raises(SpecError, match=r"controller.*reward: towards for sac_her; allowed: sparse, dense"):
        dr.load_spec(goal_spec(reward="towards"))
    with pytest.raises(SpecError, match=r"controller.*reward: sparse for sac; allowed: towards, dense"):
        dr.load_spec(tiny_spec(controller={"kind": "sac", "reward": "sparse"}))
    with pytest.raises(SpecError, match=r"controller.*observe_error: true for tqc_her_joint"):
        dr.load_spec(goal_spec("tqc_her_joint", observe_error=True))


def _reference_reward(achieved, desired, reach_deg, kind):
    """The paper's rule written out: mean over joints of |angle - target| in degrees."""
    out = []
    for a, d in zip(np.asarray(achieved, dtype=np.float64), np.asarray(desired, dtype=np.float64)):
        dist = sum(abs(180.0 * x - 180.0 * y) for x, y in zip(a, d)) / len(a)
        out.append((0.0 if dist < reach_deg else -1.0) if kind == "sparse" else -dist / 180.0)
    return np.array(out)


@needs_sb3
@pytest.mark.parametrize("kind,dof,reward", [("sac_her", 2, "sparse"), ("td3_her", 1, "dense"),
                                             ("sac_her_joint", 3, "sparse")])
def test_hers_relabelled_reward_is_the_envs_reward_on_the_relabelled_goal(kind, dof, reward):
    from dreach.agents.rl import learn
    from dreach.loop.build import command_targets

    spec = dr.load_spec(goal_spec(kind, dof, budget=300, reward=reward))
    res = learn(spec, command_targets(spec, "train", False)["train"])
    buf = res.model.replay_buffer
    assert type(buf).__name__ == "HerReplayBuffer" and buf.n_sampled_goal == 4
    np.random.seed(0)
    batch = buf.sample(512)
    desired = batch.observations["desired_goal"].numpy()
    achieved_next = batch.next_observations["achieved_goal"].numpy()
    want = _reference_reward(achieved_next, desired, spec.metrics.reach_deg, reward)
    np.testing.assert_allclose(batch.rewards.numpy()[:, 0], want, atol=1e-6)
    # the goals were relabelled: most sampled desired goals are not the episode's own target
    stored = buf.observations["desired_goal"][: buf.pos if not buf.full else buf.buffer_size, 0]
    own = np.isclose(desired[:, None, :], stored[None, :, :].astype(np.float32), atol=0).all(-1).any(1)
    assert 0.5 < 1.0 - own.mean() < 1.0
    if reward == "sparse":  # both outcomes occur, so the check above is not all -1
        assert 0 < (want == 0).sum() < len(want)
    # and the env's own reward while stepping is the same function of its observation
    from dreach.agents.goal import make_goal_env

    env = make_goal_env(spec, command_targets(spec, "train", False)["train"], 2, 3)
    try:
        obs = env.reset()
        for _ in range(25):
            env.step_async(np.random.default_rng(1).uniform(-1, 1, (2, env.action_space.shape[0])))
            nxt, rew, done, infos = env.step_wait()
            last = np.stack([infos[b]["terminal_observation"]["achieved_goal"] if done[b]
                             else nxt["achieved_goal"][b] for b in range(2)])
            goal = np.stack([infos[b]["terminal_observation"]["desired_goal"] if done[b]
                             else nxt["desired_goal"][b] for b in range(2)])
            np.testing.assert_allclose(rew, _reference_reward(last, goal, spec.metrics.reach_deg, reward),
                                       atol=1e-6)
            assert obs["observation"].shape == (2, 1 if kind.endswith("_joint") else dof)
            obs = nxt
    finally:
        env.close()


@needs_sb3
def test_the_per_joint_agents_rows_come_from_the_loop_and_equal_the_env_driven_joint_by_joint():
    spec = dr.load_spec(goal_spec("sac_her_joint", 3, budget=200))
    run = dr.run(spec)
    assert set(run.targets["controller"]) == {"sac_her_joint", "ik"}
    want = run.targets[(run.targets["controller"] == "sac_her_joint") & (run.targets["phase"] == "test")]
    assert len(want) == 3 and list(run.targets.columns) == list(dr.run(dr.load_spec(tiny_spec(
        seeds=[0]))).targets.columns)
    env = dr.ReachEnv(spec, split="test")
    policy, rows = run.agent.policy, []
    for k in range(len(want)):
        _, info = env.reset(options={"target_index": k, "keep_pose": k > 0})
        while True:
            a = info["angle_deg"][:, None] / 180.0
            t = info["target_deg"][:, None] / 180.0
            obs = {"observation": a, "achieved_goal": a, "desired_goal": t}
            action, _ = run.agent.predict(obs, deterministic=True)  # one row per joint
            _, _, term, trunc, info = env.step(np.clip(action[:, 0], -1, 1))
            if term or trunc:
                rows.append(info["target_row"])
                break
    env.close()
    assert policy is run.agent.policy
    assert_same_target_rows(rows, want)


@needs_sb3
@pytest.mark.parametrize("kind", ["tqc_her", "td3_her_joint"])
def test_every_goal_kinds_agent_file_holds_tensors_only_and_gives_the_same_actions(kind):
    from dreach.agents.agent_file import agent_bytes, load_agent
    from dreach.agents.rl import AgentController, learn
    from dreach.loop.build import command_targets, make_arms

    spec = dr.load_spec(goal_spec(kind, 2, budget=120))
    res = learn(spec, command_targets(spec, "train", False)["train"])
    raw = agent_bytes(res.model, spec)
    with zipfile.ZipFile(io.BytesIO(raw)) as zf:
        assert sorted(zf.namelist()) == ["agent.json", "policy.pth"]
        state = torch.load(io.BytesIO(zf.read("policy.pth")), weights_only=True)
    assert any(k.startswith("critic") for k in state)  # the critics travel too (TQC's quantiles)
    again = load_agent(spec, raw)
    assert agent_bytes(again, spec) == raw
    arm = make_arms(spec, 1)[0]
    try:
        rng = np.random.default_rng(0)
        angle, target = rng.uniform(-90, 90, (4, 2)), rng.uniform(-90, 90, (4, 2))
        a = AgentController.for_spec(res.model, spec, arm)
        b = AgentController.for_spec(again, spec, arm)
        np.testing.assert_array_equal(a.action(a.observation(angle, target)),
                                      b.action(b.observation(angle, target)))
    finally:
        arm.close()


@needs_sb3
def test_observe_error_adds_target_minus_angle_to_the_observation():
    from dreach.agents.learn import make_train_env
    from dreach.loop.build import command_targets

    spec = dr.load_spec(tiny_spec(seeds=[0], robot={"kind": "ur5", "dof": 2},
                                  controller={"kind": "sac", "observe_error": True}))
    env = make_train_env(spec, command_targets(spec, "train", False)["train"], 2, 0, "dense")
    try:
        obs = env.reset()
        assert obs.shape == (2, 6)
        np.testing.assert_allclose(obs[:, 4:], obs[:, 2:4] - obs[:, :2], atol=1e-6)
    finally:
        env.close()
    run = dr.run(spec.model_copy(update={"controller": spec.controller.model_copy(
        update={"budget_steps": 100, "n_envs": 2, "hyper": {"learning_starts": 50, "batch_size": 16,
                                                            "net_arch": [8]}})}))
    assert run.agent.observation_space.shape == (6,)


@needs_sb3
@pytest.mark.slow
def test_one_her_agent_learns_one_joint_to_95_percent_under_the_papers_rule():
    """SAC + HER, the defaults (sparse reward, 50-cycle episodes), 1 DoF of the UR5, 3000
    environment steps; scored on 20 test targets by the full rule (5 deg held 100 cycles)."""
    spec = dr.load_spec({"robot": {"kind": "ur5", "dof": 1}, "evaluation": {"targets": 20},
                         "output": {"plots": False, "checkpoint_s": 0},
                         "controller": {"kind": "sac_her", "budget_steps": 3000}})
    run = dr.run(spec)
    test = run.targets[(run.targets["controller"] == "sac_her") & (run.targets["phase"] == "test")]
    assert len(test) == 20 and test["reached"].mean() >= 0.95, test["reached"].mean()
    assert test["ee_pos_err_mm"].median() < 20.0


@needs_sb3
def test_ppo_learns_on_normalised_observations_and_its_file_carries_the_statistics():
    from dreach.agents.agent_file import agent_bytes, load_agent
    from dreach.agents.rl import AgentController, learn
    from dreach.loop.build import command_targets, make_arms

    spec = dr.load_spec(tiny_spec(seeds=[0], robot={"kind": "ur5", "dof": 2}, controller={
        "kind": "ppo", "budget_steps": 128, "n_envs": 2, "hyper": {"n_steps": 32, "batch_size": 32,
                                                                   "net_arch": [8]}}))
    res = learn(spec, command_targets(spec, "train", False)["train"])
    rms = res.model.get_env().obs_rms
    assert rms.count > 100 and not np.allclose(rms.var, 1.0)  # statistics were gathered
    again = load_agent(spec, agent_bytes(res.model, spec))
    np.testing.assert_array_equal(again.dreach_obs_norm[0], rms.mean)
    arm = make_arms(spec, 1)[0]
    try:
        ctl = AgentController.for_spec(again, spec, arm)
        angle, target = np.array([[10.0, -30.0]]), np.array([[50.0, 20.0]])
        raw = np.concatenate([angle, target], axis=1) / 180.0
        want = np.clip((raw - rms.mean) / np.sqrt(rms.var + 1e-8), -10, 10).astype(np.float32)
        np.testing.assert_allclose(ctl.observation(angle, target), want, rtol=1e-6)
        with torch.no_grad():
            direct = res.model.policy._predict(torch.as_tensor(want), deterministic=True).numpy()
        np.testing.assert_allclose(ctl.action(ctl.observation(angle, target)), np.clip(direct, -1, 1))
    finally:
        arm.close()
    with pytest.raises(SpecError, match=r"controller.hyper.normalize: 1; allowed: true or false"):
        from dreach.agents.learn import resolved_hyper

        resolved_hyper(dr.load_spec(tiny_spec(controller={"kind": "ppo", "hyper": {"normalize": 1}})))


@needs_sb3
@pytest.mark.parametrize("kind", ["sac_her", "sac_her_joint"])
def test_her_training_episodes_give_targets_csv_rows_from_the_loop(kind):
    """Each ended training episode is one phase-train row of the loop's row builder: cut short at
    episode_steps (not reached by the full rule: no hold was asked for), its distance the one the
    goal view observed at the episode's last cycle; learn() returns them as for the plain kinds."""
    from dreach.agents.goal import make_goal_env
    from dreach.agents.rl import learn
    from dreach.loop.build import command_targets

    strict = {"reach_deg": 0.01, "hold_steps": 100, "timeout_steps": 1000}  # no reach in 10 cycles
    spec = dr.load_spec({**goal_spec(kind, dof=2, budget=200), "metrics": strict})
    train = command_targets(spec, "train", False)["train"]
    env = make_goal_env(spec, train, 1, 0)
    try:
        obs = env.reset()
        for _ in range(spec.controller.episode_steps):
            obs, _, done, infos = env.step(np.zeros((1, env.action_space.shape[0])))
        assert done[0] and len(env.rows) == 1
        end = infos[0]["terminal_observation"]
        row = env.rows[0]
        assert not row["reached"] and np.isnan(row["steps_to_reach"]) and row["dof"] == 2
        if kind == "sac_her":  # the whole arm: the row's mean distance is the observed one
            seen = 180.0 * np.abs(end["achieved_goal"].astype(np.float64) - end["desired_goal"]).mean()
            assert row["mean_dist_deg"] == pytest.approx(seen, abs=1e-4)
        assert row["target_id"] in set(train.ids.tolist())
    finally:
        env.close()
    # the tiny spec's loose rule (20 deg held 3 cycles): the loop ends the target itself, its row
    loose = dr.load_spec(goal_spec(kind, dof=2, budget=200))
    env = make_goal_env(loose, train, 1, 0)
    try:
        env.reset()
        for _ in range(3):
            _, _, done, _ = env.step(np.zeros((1, env.action_space.shape[0])))
        assert done[0] and env.rows[0]["reached"] and env.rows[0]["steps_to_reach"] == 3
    finally:
        env.close()
    res = learn(spec, train)
    rows = res.train_rows
    assert len(rows) == 200 // spec.controller.episode_steps
    assert set(rows["phase"]) == {"train"} and set(rows["controller"]) == {kind}
    assert set(rows["reward"]) == {"sparse"} and not rows["reached"].any()
    assert rows["ee_pos_err_mm"].notna().all() and (rows["ee_pos_err_mm"] >= 0).all()

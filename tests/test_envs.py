"""dreach/Reach-v0: the Gymnasium checker, the vector forms, and the same rows as ``dreach
evaluate`` for the IK controller and the trained network driven through the env."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pandas as pd
import pytest
from gymnasium.utils.env_checker import check_env
from tiny import tiny_spec

import dreach
import dreach.envs
from dreach.arms.ik.targets import TargetSet
from dreach.envs import ReachEnv, ReachVectorEnv, split_observation


def _fk_targets(robot: str, dof: int, n: int = 8) -> TargetSet:
    """Targets at random joint angles within the limits, posed by the arm's own FK."""
    from dreach.arms.sim.arm import Arm

    spec = dreach.load_spec({"robot": {"kind": "chain", "dof": dof}})
    arm = Arm(spec.robot)
    rng = np.random.default_rng(0)
    q = rng.uniform(np.maximum(arm.lower_deg, -90), np.minimum(arm.upper_deg, 90), (n, dof))
    poses = [arm.fk_deg(x) for x in q]
    arm.close()
    return TargetSet(np.arange(n), q, np.array([p for p, _ in poses]), np.array([r for _, r in poses]))


@pytest.mark.parametrize("robot", ["ur5", "panda"])
def test_check_env_passes_for_built_in_arms(robot):
    env = ReachEnv(robot=robot)
    check_env(env, skip_render_check=True)
    assert env.observation_space.shape == (2 * env.core.dof,)
    env.close()


def test_check_env_passes_for_a_13_joint_chain():
    env = ReachEnv({"robot": {"kind": "chain", "dof": 13}}, targets=_fk_targets("chain", 13))
    check_env(env, skip_render_check=True)
    assert env.action_space.shape == (13,)
    env.close()


def test_registered_and_made_by_gymnasium_also_as_vector_envs():
    env = gym.make("dreach/Reach-v0", spec=tiny_spec(seeds=[0]))
    obs, info = env.reset(seed=3)
    assert obs.shape == (2,) and {"mean_dist_deg", "ee_pos_err_mm", "hold"} <= set(info)
    env.close()
    sync = gym.make_vec("dreach/Reach-v0", num_envs=2, vectorization_mode="sync", spec=tiny_spec(seeds=[0]))
    assert sync.reset(seed=0)[0].shape == (2, 2)
    sync.close()
    vec = gym.make_vec("dreach/Reach-v0", num_envs=3, vectorization_mode="vector_entry_point",
                       spec=tiny_spec(seeds=[0]))
    assert isinstance(vec.unwrapped, ReachVectorEnv)
    vec.close()


def test_observation_action_and_reward_follow_their_documented_units():
    env = ReachEnv(tiny_spec(seeds=[0]), reward="towards")
    obs, info = env.reset(options={"target_index": 2})
    angle, target = split_observation(obs)
    np.testing.assert_allclose(angle, info["angle_deg"], atol=1e-12)
    np.testing.assert_allclose(target, env.core.targets.q_deg[2, :1], atol=1e-12)
    towards = np.sign(target - angle)
    obs2, r, term, trunc, info2 = env.step(towards)  # a full-speed move towards the target
    np.testing.assert_allclose(info2["angle_deg"] - info["angle_deg"], towards * env.max_step_deg)
    assert r == 1.0 and not term and not trunc
    _, r_away, *_ = env.step(-towards)
    assert r_away == 0.0
    dense = ReachEnv(tiny_spec(seeds=[0]), reward="dense")
    dense.reset(options={"target_index": 2})
    _, r_dense, *_, info3 = dense.step(np.zeros(1))
    assert r_dense == pytest.approx(-info3["mean_dist_deg"] / 180.0)


def _episodes(env, act, n_targets: int) -> list[dict]:
    rows = []
    for k in range(n_targets):
        obs, info = env.reset(options={"target_index": k, "keep_pose": k > 0})
        while True:
            obs, _, term, trunc, info = env.step(act(info))
            if term or trunc:
                rows.append(info["target_row"])
                break
    return rows


def test_ik_controller_through_the_env_gives_the_rows_of_dreach_evaluate():
    spec = dreach.load_spec(tiny_spec(seeds=[5], robot={"kind": "ur5", "dof": 6}))
    run = dreach.run(spec)
    ik = run.targets[run.targets["controller"] == "ik"].reset_index(drop=True)
    env = ReachEnv(spec, split="test")
    limit = env.max_step_deg
    rows = _episodes(env, lambda i: np.clip((i["target_deg"] - i["angle_deg"]) / limit, -1, 1), len(ik))
    env.close()
    got = pd.DataFrame(rows)
    assert got["target_id"].tolist() == ik["target_id"].tolist()
    assert got["reached"].tolist() == ik["reached"].tolist()
    np.testing.assert_array_equal(got["steps_to_reach"], ik["steps_to_reach"])
    np.testing.assert_allclose(got["mean_dist_deg"], ik["mean_dist_deg"], atol=1e-6)


def test_trained_network_through_the_env_gives_the_rows_of_dreach_evaluate():
    spec = dreach.load_spec(tiny_spec(seeds=[5, 6]))
    run = dreach.run(spec)
    weights = dreach.Weights(run.weights)
    for k, seed in enumerate([5, 6]):
        want = run.targets[(run.targets["controller"] == "snn") & (run.targets["phase"] == "test")
                           & (run.targets["seed"] == seed)].reset_index(drop=True)
        policy = dreach.SNNPolicy.from_weights(weights, run=k)
        env = ReachEnv(spec, split="test")
        limit = env.max_step_deg
        rows = _episodes(env, lambda i, p=policy, m=limit: np.clip(p(i["angle_deg"], i["target_deg"]) / m, -1, 1),
                         len(want))
        env.close()
        got = pd.DataFrame(rows)
        assert got["reached"].tolist() == want["reached"].tolist(), seed
        np.testing.assert_array_equal(got["steps_to_reach"], want["steps_to_reach"])
        np.testing.assert_allclose(got["mean_dist_deg"], want["mean_dist_deg"], atol=1e-6)


def test_vector_env_steps_many_arms_and_resets_each_on_the_next_step():
    vec = ReachVectorEnv(4, tiny_spec(seeds=[0]))
    obs, _ = vec.reset(seed=1)
    assert obs.shape == (4, 2)
    ended_seen = False
    for _ in range(200):
        angle, target = split_observation(obs)
        obs, r, term, trunc, _ = vec.step(np.clip((target - angle) / vec.core.max_step_deg, -1, 1))
        if (term | trunc).any():
            ended_seen = True
            ended = term | trunc
            obs, r2, term2, trunc2, _ = vec.step(np.zeros((4, 1)))
            assert np.all(r2[ended] == 0.0) and not (term2[ended] | trunc2[ended]).any()
    assert ended_seen
    vec.close()


def test_bad_input_is_one_line_dreach_errors():
    env = ReachEnv(tiny_spec(seeds=[0]))
    with pytest.raises(dreach.DreachError, match="call reset"):
        env.step(np.zeros(1))
    env.reset(seed=0)
    with pytest.raises(dreach.DreachError, match=r"action: shape \(2,\); allowed: \(1,\)"):
        env.step(np.zeros(2))
    with pytest.raises(dreach.DreachError, match="action: holds NaN"):
        env.step(np.array([np.nan]))
    with pytest.raises(dreach.DreachError, match=r"outside the action space; allowed: \[-1, 1\]"):
        env.step(np.array([1.5]))
    with pytest.raises(dreach.DreachError, match="options.target_index"):
        env.reset(options={"target_index": 10**6})
    with pytest.raises(dreach.DreachError, match="unknown key"):
        env.reset(options={"target": 1})
    with pytest.raises(dreach.DreachError, match="reward: 'x'; allowed: towards, dense"):
        ReachEnv(tiny_spec(seeds=[0]), reward="x")
    env.close()


def test_actions_must_be_real_numbers_and_options_their_documented_types():
    """A string or dict action was a plain ValueError/TypeError, a complex one silently lost its
    imaginary part, and keep_pose "no" kept the pose (bool("no"))."""
    from dreach.exceptions import EnvError

    env = ReachEnv(tiny_spec(seeds=[0]))
    env.reset(seed=0)
    for action, pattern in (("0.5", r"^action: a str; allowed: real numbers"),
                            ({"a": 0.5}, r"^action: a dict; allowed: real numbers"),
                            (np.array([0.5 + 0.5j]), r"^action: complex128 values; allowed: real numbers"),
                            ([0.5 + 0j], r"^action: complex128 values"),
                            (np.array([True]), r"^action: bool values"),
                            ([object()], r"^action: object values"),
                            ([[0.1], [0.2, 0.3]], r"^action: not an array of numbers")):
        with pytest.raises(EnvError, match=pattern) as err:
            env.step(action)
        assert "\n" not in str(err.value) and isinstance(err.value, ValueError)
    obs, *_ = env.step([0.25])  # a list of floats is a real action
    for options, pattern in (({"keep_pose": "no"}, r"^options.keep_pose: 'no'; allowed: true or false"),
                             ({"keep_pose": 1}, r"^options.keep_pose: 1;"),
                             ({"target_index": True}, r"^options.target_index: True;"),
                             ({"target_index": 1.0}, r"^options.target_index: 1.0;"),
                             ("keep_pose", r"^options: a str; allowed: a dict")):
        with pytest.raises(EnvError, match=pattern):
            env.reset(options=options)
    env.reset(options={"target_index": np.int64(1), "keep_pose": np.bool_(True)})
    env.close()
    with pytest.raises(EnvError, match=r"^num_envs: 1000000; allowed: an integer in 1-4096$"):
        dreach.ReachVectorEnv(10**6, tiny_spec(seeds=[0]))
    vec = dreach.ReachVectorEnv(2, tiny_spec(seeds=[0]))
    # the vector env's options are ReachEnv's (target_index also one per arm), checked alike
    with pytest.raises(EnvError, match=r"^options.keep_pose: 'no'; allowed: true or false"):
        vec.reset(options={"keep_pose": "no"})
    with pytest.raises(EnvError, match=r"^options: a str; allowed: a dict"):
        vec.reset(options="target_index")
    vec.reset(seed=0, options={})
    with pytest.raises(EnvError, match=r"^action: complex128 values"):
        vec.step(np.zeros((2, 1), dtype=complex))
    vec.close()


def test_render_rgb_array_shows_the_arm():
    env = ReachEnv(tiny_spec(seeds=[0]), render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (240, 320, 3) and frame.std() > 5
    env.close()


def test_chain_is_made_as_on_the_command_line_robot_chain_with_dof():
    env = gym.make("dreach/Reach-v0", robot="chain", dof=4)
    named = ReachEnv(robot="chain4")
    assert env.observation_space.shape == named.observation_space.shape == (8,)
    assert env.unwrapped.core.spec.robot == named.core.spec.robot
    env.close()
    named.close()
    with pytest.raises(dreach.DreachError, match="dof: required with robot='chain'"):
        ReachEnv(robot="chain")


def test_an_env_never_writes_into_the_working_dir(tmp_path, monkeypatch):
    """No spec: the UR5's committed datasets; a robot without committed ones: its datasets are
    generated into the per-user cache ($XDG_CACHE_HOME/dreach without platformdirs), once."""
    import sys

    work, cache = tmp_path / "work", tmp_path / "cache"
    work.mkdir()
    monkeypatch.chdir(work)
    monkeypatch.setenv("XDG_CACHE_HOME", str(cache))
    monkeypatch.setitem(sys.modules, "platformdirs", None)  # the fallback rule
    ReachEnv().close()
    gym.make("dreach/Reach-v0", robot="chain", dof=3).close()
    assert list(work.iterdir()) == []
    made = sorted(p.name for p in (cache / "dreach" / "datasets").iterdir())
    assert made == ["chain3_test.csv", "chain3_test.json", "chain3_train.csv", "chain3_train.json"]


def test_vector_env_takes_target_index_targets_and_reports_ee_errors():
    mine = TargetSet.from_joints("ur5", [[20.0, -30, 40, 0, 0, 0], [-10.0, 10, 0, 0, 0, 0],
                                         [0.0, 0, 0, 0, 0, 0]])
    vec = ReachVectorEnv(3, targets=mine)
    one = ReachEnv(targets=mine)
    assert np.array_equal(vec.max_step_deg, one.max_step_deg)
    obs, info = vec.reset(seed=0, options={"target_index": 1})
    assert info["target_id"].tolist() == [1, 1, 1]
    _, one_info = one.reset(options={"target_index": 1})
    assert info["ee_pos_err_mm"] == pytest.approx([one_info["ee_pos_err_mm"]] * 3, abs=1e-9)
    obs, info = vec.reset(options={"target_index": [2, 0, 1]})
    assert info["target_id"].tolist() == [2, 0, 1]
    assert np.allclose(split_observation(obs)[1], mine.q_deg[[2, 0, 1]])
    # at its target the arm's EE error is 0 (target 2 is the start pose)
    assert info["ee_pos_err_mm"][0] == pytest.approx(0.0, abs=1e-6)
    # a step's info: every key of ReachEnv's but the angles, one value per arm
    angle, target = split_observation(obs)
    act = np.clip((target - angle) / vec.max_step_deg, -1, 1)
    obs, _, _, _, info = vec.step(act)
    _, one_info = one.reset(options={"target_index": 1})
    _, _, _, _, one_info = one.step(act[2])
    for key in ("mean_dist_deg", "sigma_deg", "hold", "steps", "ee_pos_err_mm", "ee_rot_err_deg",
                "target_id"):
        assert info[key].shape == (3,), key
        assert info[key][2] == pytest.approx(one_info[key], abs=1e-9), key
    assert not info["_target_row"].any()
    for bad in (3, -1, [0, 1], 1.5, "x"):
        with pytest.raises(dreach.DreachError, match="options.target_index"):
            vec.reset(options={"target_index": bad})
    with pytest.raises(dreach.DreachError, match="unknown key"):
        vec.reset(options={"target": 1})
    vec.close()
    one.close()


def test_an_agent_through_the_env_holds_a_still_arm_with_still_joints_hold():
    """Dynamic stepping under gravity, zero actions for 30 cycles at the UR5's outstretched home:
    with robot.still_joints hold the shoulder stays at the first cycle's offset, followed (the
    default) its sag adds up 30 x (docs/robots.md)."""
    drift = {}
    for still in ("follow", "hold"):
        robot = {"dof": 2, "stepping": "dynamic", "position_gain": 1.0, "still_joints": still}
        env = ReachEnv(tiny_spec(seeds=[0], robot=robot, metrics={"timeout_steps": 100}))
        _, info = env.reset(options={"target_index": 0})
        start = info["angle_deg"].copy()
        drift[still] = []
        for _ in range(30):
            *_, info = env.step(np.zeros(2))
            drift[still].append(float(np.abs(info["angle_deg"] - start).max()))
        env.close()
    assert drift["hold"][0] == drift["follow"][0] > 0.0
    assert max(drift["hold"]) <= 1.01 * drift["hold"][0]
    assert drift["follow"][29] == pytest.approx(30 * drift["follow"][0], rel=0.05)

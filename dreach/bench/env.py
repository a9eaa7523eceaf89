"""bench-env: what the Gymnasium interface costs against the loop, and what batching buys.

Two measurements, each on one core, the same arm and targets:
- ``env_vs_loop``: one 150 ms cycle of ``dreach/Reach-v0`` driven by an :class:`SNNPolicy`
  (learning frozen), against the same cycle inside ``dreach run``'s loop (the frozen test stage:
  SNN controller, step rows recorded), both per cycle of wall time;
- ``vector``: steps per second of :class:`ReachVectorEnv` with ``n`` arms against one
  :class:`ReachEnv`, both under the IK policy (full speed towards the IK angles).
"""

from __future__ import annotations

import time

import numba
import numpy as np

from ..envs import ReachEnv, ReachVectorEnv, split_observation
from ..loop import Phase, ReachLoop, SNNController, closed_loop
from ..loop.build import load_targets, make_arms, make_networks
from ..loop.policy import SNNPolicy
from ..loop.results import StepLog
from ..spec import load_spec


def _spec(dof: int):
    return load_spec({"robot": {"kind": "ur5", "dof": dof}, "network": {"preset": "dreach"},
                      "metrics": {"timeout_steps": 1_000_000, "hold_steps": 1_000_000}})


def env_vs_loop(dof: int = 6, cycles: int = 200, repeats: int = 3) -> dict:
    """Seconds per cycle: the env with the SNN policy, and the loop's own SNN cycle (best of
    ``repeats``; targets never end within ``cycles``)."""
    spec = _spec(dof)
    env_s, loop_s = [], []
    for _ in range(repeats):
        policy = SNNPolicy.from_spec(spec, learning=False)
        env = ReachEnv(spec, split="test")
        _, info = env.reset(options={"target_index": 0})
        limit = env.max_step_deg
        policy(info["angle_deg"], info["target_deg"])  # compiled, warm
        t0 = time.perf_counter()
        for _ in range(cycles):
            _, _, _, _, info = env.step(np.clip(policy(info["angle_deg"], info["target_deg"]) / limit,
                                                -1, 1))
        env_s.append((time.perf_counter() - t0) / cycles)
        env.close()
        nets = make_networks(spec, [0])
        arms = make_arms(spec, 1)
        loop = ReachLoop(SNNController(nets), arms, dof, load_targets(spec, "test"),
                         [Phase("test", "none", "towards", steps=cycles)], spec.metrics, [0],
                         StepLog(), spec.loop, learns_after=False)
        loop.reset()
        loop.step()  # warm
        t0 = time.perf_counter()
        closed_loop(loop)
        loop_s.append((time.perf_counter() - t0) / (cycles - 1))
        arms[0].close()
    return {"dof": dof, "cycles": cycles, "env_s_per_cycle": min(env_s),
            "loop_s_per_cycle": min(loop_s), "ratio": min(env_s) / min(loop_s)}


def _ik_actions(obs: np.ndarray, limit: np.ndarray) -> np.ndarray:
    angle, target = split_observation(obs)
    return np.clip((target - angle) / limit, -1.0, 1.0)


def vector_speedup(n: int = 64, dof: int = 6, steps: int = 300, repeats: int = 3) -> dict:
    """Env steps per second (one step of one arm = one env step): ``n`` arms in one vector env
    against one env, IK policy, best of ``repeats``."""
    # the paper's reach rules: episodes end (reached, held 100 cycles) and reset meanwhile
    spec = load_spec({"robot": {"kind": "ur5", "dof": dof}})
    one_rate, vec_rate = [], []
    for _ in range(repeats):
        env = ReachEnv(spec)
        obs, _ = env.reset(seed=0)
        t0 = time.perf_counter()
        for _ in range(steps):
            obs, _, term, trunc, _ = env.step(_ik_actions(obs, env.max_step_deg))
            if term or trunc:
                obs, _ = env.reset()
        one_rate.append(steps / (time.perf_counter() - t0))
        env.close()
        vec = ReachVectorEnv(n, spec)
        obs, _ = vec.reset(seed=0)
        t0 = time.perf_counter()
        for _ in range(steps):
            obs, *_ = vec.step(_ik_actions(obs, vec.core.max_step_deg))
        vec_rate.append(n * steps / (time.perf_counter() - t0))
        vec.close()
    return {"n": n, "dof": dof, "steps": steps, "one_env_steps_per_s": max(one_rate),
            "vector_env_steps_per_s": max(vec_rate), "speedup": max(vec_rate) / max(one_rate)}


def batched_policy(n: int = 16, dof: int = 6, cycles: int = 200, repeats: int = 3) -> dict:
    """The SNN policy's cost per arm-step in a vector env of ``n`` arms: one :class:`SNNPolicy`
    with ``batch=n`` (one engine call per cycle) against ``n`` one-arm policies (one call per arm),
    both on the same observations each cycle (the copies' seeds are the one-arm policies', so
    both give the same Δθ: the same spikes, the same work). The default preset, learning frozen,
    one thread (the cost per core: on a shared machine a parallel region waits for every thread),
    best of ``repeats``; ``vector_s_per_arm_step``: the whole cycle of the vector env with the
    batched policy, per arm."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        return _batched_policy(n, dof, cycles, repeats)
    finally:
        numba.set_num_threads(threads)


def _batched_policy(n: int, dof: int, cycles: int, repeats: int) -> dict:
    spec = load_spec({"robot": {"kind": "ur5", "dof": dof},
                      "metrics": {"timeout_steps": 1_000_000, "hold_steps": 1_000_000}})
    one_s, batch_s, vec_s, same = [], [], [], True
    for _ in range(repeats):
        singles = [SNNPolicy.from_spec(spec, seed=b, learning=False) for b in range(n)]
        many = SNNPolicy.from_spec(spec, seed=0, learning=False, batch=n)
        vec = ReachVectorEnv(n, spec, split="test")
        obs, _ = vec.reset(seed=0, options={"target_index": np.arange(n) % len(vec.core.targets)})
        t_one = t_many = t_env = 0.0
        for cycle in range(cycles + 1):  # cycle 0 compiles and warms up
            angle, target = split_observation(obs)
            t0 = time.perf_counter()
            delta = many(angle, target)
            t1 = time.perf_counter()
            each = np.stack([p(angle[b], target[b]) for b, p in enumerate(singles)])
            t2 = time.perf_counter()
            same &= bool(np.array_equal(each, delta))
            obs, *_ = vec.step(np.clip(delta / vec.max_step_deg, -1, 1))
            if cycle:
                t_many, t_one, t_env = t_many + t1 - t0, t_one + t2 - t1, t_env + time.perf_counter() - t2
        vec.close()
        one_s.append(t_one / (cycles * n))
        batch_s.append(t_many / (cycles * n))
        vec_s.append((t_many + t_env) / (cycles * n))
    return {"n": n, "dof": dof, "cycles": cycles, "preset": spec.network.preset,
            "one_policy_s_per_step": min(one_s), "batched_policy_s_per_arm_step": min(batch_s),
            "vector_s_per_arm_step": min(vec_s), "ratio": min(batch_s) / min(one_s),
            "same_actions": same}

"""One call of the public ``SNNPolicy`` timed as a user makes it, beside the run's floor.

A 7-joint policy (a Panda's arm) of the default preset, learning frozen, called on angles that
follow its own moves towards fixed targets: per call the process CPU seconds (numba on one
thread) and the wall seconds. :func:`dreach.bench.summary.summarize` sets it against
``POLICY_JOINTS`` x the floor of one joint-cycle (:func:`dreach.bench.floor.floor_per_joint_cycle`)
measured in the same run.
"""

from __future__ import annotations

import time

import numba
import numpy as np

from ..loop.policy import SNNPolicy
from ..spec import DEFAULT_PRESET, NetworkSpec

POLICY_JOINTS = 7
POLICY_CALLS = 40
POLICY_WARMUP = 3


def measure_policy_call(seed: int = 0, calls: int = POLICY_CALLS, warmup: int = POLICY_WARMUP,
                        n_joints: int = POLICY_JOINTS, preset: str = DEFAULT_PRESET) -> dict:
    """CPU and wall seconds of ``calls`` calls of a frozen ``n_joints``-joint policy (after
    ``warmup`` untimed ones; numba's threads set to 1 for the calls, restored after)."""
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        policy = SNNPolicy(NetworkSpec(preset=preset), n_joints, seed=seed)
        rng = np.random.default_rng(seed)
        target = rng.uniform(-90.0, 90.0, n_joints)
        angle = target + rng.uniform(-30.0, 30.0, n_joints)
        cpu, wall = [], []
        for k in range(warmup + calls):
            t0, c0 = time.perf_counter(), time.process_time()
            move = policy(angle, target)
            c1, t1 = time.process_time(), time.perf_counter()
            if k >= warmup:
                cpu.append(c1 - c0)
                wall.append(t1 - t0)
            angle = angle + move
    finally:
        numba.set_num_threads(threads)
    return {"joints": n_joints, "preset": preset, "calls": calls,
            "cpu_s_median": float(np.median(cpu)), "cpu_s_best": float(np.min(cpu)),
            "wall_s_median": float(np.median(wall))}


def policy_over_floor(policy: dict | None, floor_jc: dict | None) -> dict | None:
    """The call's CPU seconds (median and best) over ``joints`` x the floor of one joint-cycle;
    None where either was not measured."""
    if not policy or "error" in policy or not floor_jc:
        return None
    base = policy["joints"] * floor_jc["s"]
    return {"median": policy["cpu_s_median"] / base, "best": policy["cpu_s_best"] / base,
            "floor_s": base}

"""The Trac-IK benchmark protocol on a robot: solve rate and solve times of :func:`solve_ik`.

Protocol (Beeson & Ames 2015, trac_ik README): ``n`` joint configurations uniform within the
joint limits, FK (placo) to a 6-D pose, IK seeded from the mid-limit configuration (all
zeros for the UR5), 1e-5 m / 1e-5 rad pose error, a per-solve budget of ``timeout_ms`` (restarts until it
is spent); a failure, or a success after the budget, counts as a failure at ``timeout_ms``.
"""

from __future__ import annotations

import gc
import time

import numpy as np

from ...files.io import package_versions
from .solver import load_robot_model, solve_ik

BENCH_TOL = 1e-5
MAX_RESTARTS = 100_000  # the time budget ends a solve, not the restart count


# Trac-IK v1.5.1's published solve rate and mean time (5 ms budget) for the arms it reports
TRAC_IK_PUBLISHED = {"ur5": (0.9917, 0.37), "panda": (0.9988, 0.37), "ur3": (0.9860, 0.45),
                     "ur10": (0.9933, 0.36)}


CLOCKS = {"wall": time.perf_counter, "cpu": time.thread_time}


def run_bench_ik(n: int, seed: int, timeout_ms: float = 5.0, method: str = "dls",
                 robot: str = "ur5", clock: str = "wall") -> dict:
    """Run the protocol on ``robot`` (a built-in name); returns solve_rate, mean/median/p99/max
    ms, n and solver effort. ``clock``: ``wall`` (the protocol's) or ``cpu`` (this thread's CPU
    time: the same budget, not cut short when other processes take the cores)."""
    t0 = time.perf_counter()
    model = load_robot_model(robot)
    rng = np.random.default_rng(seed)
    q_true = rng.uniform(model.lower_deg, model.upper_deg, size=(n, model.n_joints))
    targets = [model.fk(q) for q in q_true]
    seed_deg = 0.5 * (model.lower_deg + model.upper_deg)
    solve_ik(model, targets[0], seed_deg, method=method)  # compile / load the kernel once
    restart_rng = np.random.default_rng([seed, 1])
    times_ms = np.empty(n)
    solved = np.zeros(n, dtype=bool)
    iterations = np.empty(n)
    restarts = np.empty(n)
    gc.disable()  # a collection pause inside one 5 ms budget would count as a failure
    try:
        _timed_loop(model, targets, seed_deg, restart_rng, timeout_ms, method,
                    solved, times_ms, iterations, restarts, CLOCKS[clock])  # fmt: skip
    finally:
        gc.enable()
    return {
        "robot": robot,
        "n": int(n),
        "seed": int(seed),
        "method": method,
        "timeout_ms": float(timeout_ms),
        "clock": clock,
        "tol": BENCH_TOL,
        "solve_rate": float(solved.mean()),
        "failures": int((~solved).sum()),
        "mean_ms": float(times_ms.mean()),
        "median_ms": float(np.median(times_ms)),
        "p99_ms": float(np.percentile(times_ms, 99)),
        "max_ms": float(times_ms.max()),
        "mean_iterations": float(iterations.mean()),
        "mean_restarts": float(restarts.mean()),
        "wall_s": time.perf_counter() - t0,
        "versions": package_versions("placo", "pin", "numba", "numpy"),
    }


def _timed_loop(
    model, targets, seed_deg, rng, timeout_ms, method, solved, times_ms, iters, restarts, clock
):
    """Solve every target under the budget; fill the per-target arrays."""
    for i, target in enumerate(targets):
        res = solve_ik(
            model, target, seed_deg, pos_tol_m=BENCH_TOL, rot_tol_rad=BENCH_TOL,
            restarts=MAX_RESTARTS, rng=rng, timeout_ms=timeout_ms, method=method, clock=clock,
        )  # fmt: skip
        ok = res.converged and res.time_ms <= timeout_ms
        solved[i] = ok
        times_ms[i] = res.time_ms if ok else timeout_ms
        iters[i], restarts[i] = res.iterations, res.restarts_used

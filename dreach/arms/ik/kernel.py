"""The IK solver's numba kernel: forward kinematics and Jacobian of a serial chain, a 6x6 Cholesky
solve and the damped-least-squares Newton restarts of :func:`dls_solve`; arrays in and out, no
I/O (:mod:`dreach.arms.ik.solver` reads the chain from placo and checks the answer). Compiled with
:func:`dreach.jit.kernel`: ``dls_solve`` contains ``log3`` of :mod:`dreach.geometry`, so its
cache is stamped by every compiled source, not by this file alone.
"""

from __future__ import annotations

import numpy as np

from ...geometry import log3
from ...jit import kernel

STEP_CLAMP_RAD = 0.5
STAGNATION_ITERS = 12

_log3 = log3  # the kernel's rotation log (one copy, in dreach.geometry)


@kernel
def _matmul3(a, b, out) -> None:
    """out = a @ b for 3x3 (numba's @ needs scipy's BLAS, which is not a dependency)."""
    for i in range(3):
        for j in range(3):
            out[i, j] = a[i, 0] * b[0, j] + a[i, 1] * b[1, j] + a[i, 2] * b[2, j]


@kernel
def _fk_jac(q, place_r, place_p, axes, tool_r, tool_p, rot, pos, jac, scratch) -> None:
    """Tool pose (rot (3,3), pos (3,)) and world-aligned Jacobian jac (6, n) at the tool.

    ``scratch`` (n, 6) receives each joint's world origin and axis.
    """
    n = q.shape[0]
    cur_r = np.eye(3)
    tmp = np.empty((3, 3))
    jr = np.empty((3, 3))
    cp = np.zeros(3)
    for i in range(n):
        for r in range(3):
            cp[r] += (
                cur_r[r, 0] * place_p[i, 0]
                + cur_r[r, 1] * place_p[i, 1]
                + cur_r[r, 2] * place_p[i, 2]
            )
        _matmul3(cur_r, place_r[i], tmp)
        a = axes[i]
        for r in range(3):
            scratch[i, r] = cp[r]
            scratch[i, 3 + r] = tmp[r, 0] * a[0] + tmp[r, 1] * a[1] + tmp[r, 2] * a[2]
        c, s = np.cos(q[i]), np.sin(q[i])
        t = 1.0 - c
        jr[0, 0] = c + a[0] * a[0] * t
        jr[0, 1] = a[0] * a[1] * t - a[2] * s
        jr[0, 2] = a[0] * a[2] * t + a[1] * s
        jr[1, 0] = a[1] * a[0] * t + a[2] * s
        jr[1, 1] = c + a[1] * a[1] * t
        jr[1, 2] = a[1] * a[2] * t - a[0] * s
        jr[2, 0] = a[2] * a[0] * t - a[1] * s
        jr[2, 1] = a[2] * a[1] * t + a[0] * s
        jr[2, 2] = c + a[2] * a[2] * t
        _matmul3(tmp, jr, cur_r)
    for r in range(3):
        pos[r] = cp[r] + cur_r[r, 0] * tool_p[0] + cur_r[r, 1] * tool_p[1] + cur_r[r, 2] * tool_p[2]
    _matmul3(cur_r, tool_r, rot)
    for i in range(n):
        d0, d1, d2 = pos[0] - scratch[i, 0], pos[1] - scratch[i, 1], pos[2] - scratch[i, 2]
        z0, z1, z2 = scratch[i, 3], scratch[i, 4], scratch[i, 5]
        jac[0, i] = z1 * d2 - z2 * d1
        jac[1, i] = z2 * d0 - z0 * d2
        jac[2, i] = z0 * d1 - z1 * d0
        jac[3, i], jac[4, i], jac[5, i] = z0, z1, z2


@kernel
def _solve_spd6(a, b, out) -> None:
    """Solve a (6,6) x = b for a symmetric positive-definite a (Cholesky, in place on a)."""
    for j in range(6):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        a[j, j] = np.sqrt(max(s, 1e-300))
        for i in range(j + 1, 6):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / a[j, j]
    for i in range(6):
        s = b[i]
        for k in range(i):
            s -= a[i, k] * out[k]
        out[i] = s / a[i, i]
    for i in range(5, -1, -1):
        s = out[i]
        for k in range(i + 1, 6):
            s -= a[k, i] * out[k]
        out[i] = s / a[i, i]


@kernel
def dls_solve(
    q_starts, place_r, place_p, axes, tool_r, tool_p, target_r, target_p,
    lo, hi, wrap, pos_tol, rot_tol, rot_w, max_iters, limit_aware, q_out, stats,
):  # fmt: skip
    """Newton/DLS from each row of ``q_starts`` (k, n) until one start meets both tolerances.

    Writes the best angles (rad) to ``q_out`` (n,) and ``stats`` = [converged, iterations,
    starts used, pos_err_m, rot_err_rad]. Error: e = [p_t - p, w log3(R_t R^T)] (world frame,
    w = ``rot_w`` in [0, 1]: 0 leaves the orientation free, 1 is the full pose; the orientation
    rows of J are scaled by w too, and the orientation test is w |log3| < rot_tol);
    step dq = J^T (J J^T + lam I)^-1 e with lam = 1e-3 |e|^2 + 1e-12, clamped to 0.5 rad.
    With ``limit_aware``, a joint sitting on a limit that the step pushes further out is taken
    out of J and the step recomputed, so the other joints make up for it (measured on the Panda:
    half the iterations and restarts of plain clamping). A start is abandoned after 12
    iterations without a 10 % improvement.
    """
    n = q_starts.shape[1]
    rot = np.empty((3, 3))
    rel = np.empty((3, 3))
    pos = np.empty(3)
    jac = np.empty((6, n))
    scratch = np.empty((n, 6))
    err = np.empty(6)
    y = np.empty(6)
    a = np.empty((6, 6))
    w = np.empty(3)
    dq = np.empty(n)
    free = np.ones(n)
    q = np.empty(n)
    best = np.inf
    total = 0
    for k in range(q_starts.shape[0]):
        q[:] = q_starts[k]
        start_best = np.inf
        since = 0
        for _ in range(max_iters):
            _fk_jac(q, place_r, place_p, axes, tool_r, tool_p, rot, pos, jac, scratch)
            total += 1
            if rot_w != 1.0:
                for i in range(3, 6):
                    for c in range(n):
                        jac[i, c] *= rot_w
            for i in range(3):
                err[i] = target_p[i] - pos[i]
            pe = np.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
            for i in range(3):  # rel = R_t R^T
                for j in range(3):
                    rel[i, j] = (
                        target_r[i, 0] * rot[j, 0]
                        + target_r[i, 1] * rot[j, 1]
                        + target_r[i, 2] * rot[j, 2]
                    )
            re_raw = _log3(rel, w)
            re = rot_w * re_raw
            err[3], err[4], err[5] = rot_w * w[0], rot_w * w[1], rot_w * w[2]
            score = pe + re
            if pe < pos_tol and re < rot_tol:
                q_out[:] = q
                stats[0], stats[1], stats[2], stats[3], stats[4] = 1.0, total, k + 1, pe, re_raw
                return
            if score < best:
                best = score
                q_out[:] = q
                stats[3], stats[4] = pe, re_raw
            if score < 0.9 * start_best:
                start_best, since = score, 0
            else:
                since += 1
                if since > STAGNATION_ITERS:
                    break
            lam = 1e-3 * (pe * pe + re * re) + 1e-12
            for c in range(n):
                free[c] = 1.0
            for _ in range(2):  # a second pass without the joints the first step pushes into a limit
                for i in range(6):
                    for j in range(i + 1):
                        s = 0.0
                        for c in range(n):
                            s += jac[i, c] * jac[j, c] * free[c]
                        a[i, j] = s
                        a[j, i] = s
                    a[i, i] += lam
                _solve_spd6(a, err, y)
                big = 0.0
                n_stuck = 0
                for c in range(n):
                    v = 0.0
                    for i in range(6):
                        v += jac[i, c] * y[i]
                    dq[c] = v * free[c]
                    big = max(big, abs(dq[c]))
                    if not wrap[c] and free[c] > 0.0 and (
                        (q[c] <= lo[c] and dq[c] < 0.0) or (q[c] >= hi[c] and dq[c] > 0.0)
                    ):
                        free[c] = 0.0
                        n_stuck += 1
                if n_stuck == 0 or not limit_aware:
                    break
            scale = STEP_CLAMP_RAD / big if big > STEP_CLAMP_RAD else 1.0
            for c in range(n):
                v = q[c] + scale * dq[c]
                if wrap[c]:
                    while v > hi[c]:
                        v -= 2.0 * np.pi
                    while v < lo[c]:
                        v += 2.0 * np.pi
                q[c] = min(hi[c], max(lo[c], v))
    stats[0], stats[1], stats[2] = 0.0, total, q_starts.shape[0]

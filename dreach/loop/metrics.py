"""The paper's metrics (section IV-B): distance to target, sigma, reach rules, batched over runs.

The metrics of adaptation (a perturbed schedule) are :mod:`.adaptation`."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal, NamedTuple

import numpy as np

from ..exceptions import SpecError
from ..jit import kernel
from ..spec import MetricsSpec

GOALS = ("towards", "away")
SUMMARY_MODES = ("final", "mean")


# ------------------------------------------------------------------------------ distances
def dist_deg(angle_deg: np.ndarray, target_deg: np.ndarray) -> np.ndarray:
    """Per-joint distance to target |theta - theta_target| in [deg] (plain difference, no wrapping).

    Args:
        angle_deg: joint angles in [deg], shape (..., J).
        target_deg: target joint angles in [deg], broadcastable to ``angle_deg``.
    """
    angle = np.asarray(angle_deg, dtype=np.float64)
    return np.abs(angle - np.asarray(target_deg, dtype=np.float64))


def mean_over_joints(distance_deg: np.ndarray) -> np.ndarray:
    """Equation 4 on precomputed per-joint distances: mean over the last axis, shape (...,)."""
    return np.asarray(distance_deg, dtype=np.float64).mean(axis=-1)


def sigma_over_joints(distance_deg: np.ndarray) -> np.ndarray:
    """Equation 5 on precomputed per-joint distances: std over the last axis with N-1.

    With one joint the N-1 estimator is undefined (0/0); we define sigma = 0.0 there.
    """
    d = np.asarray(distance_deg, dtype=np.float64)
    if d.shape[-1] < 2:
        return np.zeros(d.shape[:-1])
    return d.std(axis=-1, ddof=1)


def d_total(angle_deg: np.ndarray, target_deg: np.ndarray) -> np.ndarray:
    """Mean distance to target over joints (equation 4) in [deg]: (..., J) -> (...,)."""
    return mean_over_joints(dist_deg(angle_deg, target_deg))


def sigma(angle_deg: np.ndarray, target_deg: np.ndarray) -> np.ndarray:
    """Std over joints of the distance to target (equation 5, N-1; 0.0 for one joint) in [deg]."""
    return sigma_over_joints(dist_deg(angle_deg, target_deg))


# ------------------------------------------------------------------------------ reach rules
def ee_errors(pos_m: np.ndarray, quat_xyzw: np.ndarray, target_pos_m: np.ndarray,
              target_quat_xyzw: np.ndarray) -> tuple[float, float]:
    """End-effector errors against a target pose: position in [mm], rotation angle in [deg].

    The rotation error is the angle of the rotation between the two unit quaternions (x, y, z, w),
    2 acos |<q_a, q_b>|, so q and -q (the same rotation) give 0.
    """
    pos_err_mm = 1000.0 * float(np.linalg.norm(np.asarray(pos_m) - np.asarray(target_pos_m)))
    qa = np.asarray(quat_xyzw, dtype=np.float64)
    qb = np.asarray(target_quat_xyzw, dtype=np.float64)
    dot = abs(float(np.dot(qa / np.linalg.norm(qa), qb / np.linalg.norm(qb))))
    return pos_err_mm, float(np.degrees(2.0 * np.arccos(min(1.0, dot))))


TRACKER_ARRAYS = ("away", "hold", "misses", "steps", "done", "reached", "truncated", "last_at_target",
                  "steps_to_reach", "final_dist_deg", "final_sigma_deg", "_sum_dist_deg",
                  "_sum_sigma_deg")


def check_goal(goal: str) -> str:
    """Return ``goal`` if it is a known reach criterion, else raise SpecError naming the allowed."""
    if goal not in GOALS:
        raise SpecError(f"unknown goal {goal!r}; allowed: {', '.join(GOALS)}")
    return goal


def goal_mask(goal: str | Sequence[str] | np.ndarray, n_runs: int) -> np.ndarray:
    """Boolean (n_runs,) array, True where the run's goal is ``away``; one string applies to all."""
    if isinstance(goal, str):
        return np.full(n_runs, check_goal(goal) == "away")
    goals = np.asarray(goal)
    if goals.shape != (n_runs,):
        raise ValueError(f"goal must be one string or shape ({n_runs},), got shape {goals.shape}")
    for g in np.unique(goals):
        check_goal(str(g))
    return goals == "away"


def at_target(d_total_deg: np.ndarray, away: np.ndarray | bool, metrics: MetricsSpec) -> np.ndarray:
    """Whether each step is "at target": d_total < reach_deg (towards) or > away_deg (away).

    Both comparisons are strict, as in the paper ("smaller than 5.0", "greater than 120.0");
    a NaN distance is never at target.
    """
    d = np.asarray(d_total_deg, dtype=np.float64)
    return np.where(away, d > metrics.away_deg, d < metrics.reach_deg)


@kernel
def reach_update(d, s, with_sigma: bool, t, rules) -> None:
    """One control step of every run by the rules of :class:`ReachTracker` (its docstring is
    the specification) on its arrays ``t`` (:meth:`ReachTracker.arrays`), with each run's mean
    distance ``d`` and sigma ``s`` (B,) [deg]; a done run is left as it is.

    (The rules are this one loop over the runs, not a function per run: numba counts the
    references of every array passed to a call, ~200 ns per call for the tracker's 13.)"""
    away, hold, misses, steps, done, reached = t[0], t[1], t[2], t[3], t[4], t[5]
    last_at, to_reach, final_d, final_s, sum_d, sum_s = t[7], t[8], t[9], t[10], t[11], t[12]
    reach_deg, away_deg, miss_reset, hold_steps, timeout = rules
    for b in range(d.shape[0]):
        if done[b]:
            continue
        x = d[b]
        at = x > away_deg if away[b] else x < reach_deg  # strict; NaN is never at target
        steps[b] += 1
        if at:
            hold[b] += 1
            misses[b] = 0
            if hold[b] >= hold_steps:
                reached[b] = True
                to_reach[b] = steps[b]
                done[b] = True
        else:
            misses[b] += 1
            if misses[b] >= miss_reset:
                hold[b] = 0
        if steps[b] >= timeout:
            done[b] = True
        last_at[b] = at
        final_d[b] = x
        sum_d[b] += x
        if with_sigma:
            final_s[b] = s[b]
            sum_s[b] += s[b]


class ReachTracker:
    """The reach rules of section IV-B for one target, for B independent runs at once.

    Per run and per :meth:`update` (one control step; the first step after the target is set
    is step 1):

    1. ``steps += 1``; the step is at target or not (:func:`at_target`).
    2. At target: ``hold += 1`` and ``misses = 0``.
       Not at target: ``misses += 1``; once ``misses >= miss_reset_steps`` the hold counter is
       set to 0 (so 49 consecutive misses keep the count, the 50th erases it; misses while the
       count is already 0 change nothing).
    3. Reached when ``hold`` reaches ``hold_steps`` on this step: ``steps_to_reach = steps``.
    4. Otherwise, if ``steps == timeout_steps``, the target times out: done, not reached,
       ``steps_to_reach`` stays NaN. A reach on step ``timeout_steps`` itself counts as reached.

    Done runs are frozen: later updates leave their state unchanged. ``final_dist_deg`` and
    ``final_sigma_deg`` hold the values of the run's last counted step, ``mean_dist_deg`` and
    ``mean_sigma_deg`` the means over its counted steps (see docs/metrics.md).
    """

    def __init__(
        self,
        n_runs: int,
        metrics: MetricsSpec | None = None,
        goal: str | Sequence[str] | np.ndarray = "towards",
    ) -> None:
        """Args: n_runs: B; metrics: the reach rules (paper defaults); goal: one or (B,) goals."""
        if n_runs < 1:
            raise ValueError(f"n_runs must be >= 1, got {n_runs}")
        self.n_runs = int(n_runs)
        self.metrics = metrics if metrics is not None else MetricsSpec()
        self.away = goal_mask(goal, self.n_runs)  # (B,)
        b = self.n_runs
        self.hold = np.zeros(b, dtype=np.int64)
        self.misses = np.zeros(b, dtype=np.int64)
        self.steps = np.zeros(b, dtype=np.int64)
        self.done = np.zeros(b, dtype=bool)
        self.reached = np.zeros(b, dtype=bool)
        self.truncated = np.zeros(b, dtype=bool)
        self.last_at_target = np.zeros(b, dtype=bool)
        self.steps_to_reach = np.full(b, np.nan)
        self.final_dist_deg = np.full(b, np.nan)
        self.final_sigma_deg = np.full(b, np.nan)
        self._sum_dist_deg = np.zeros(b)
        self._sum_sigma_deg = np.zeros(b)

    def update(self, d_total_deg: np.ndarray, sigma_deg: np.ndarray | None = None) -> np.ndarray:
        """Count one control step for every run that is not done; return a copy of ``done`` (B,).

        Args:
            d_total_deg: this step's mean distance to target per run in [deg], shape (B,).
            sigma_deg: optional sigma per run in [deg], shape (B,), for the per-target summary.
        """
        d = self._check(d_total_deg, "d_total_deg")
        s = d if sigma_deg is None else self._check(sigma_deg, "sigma_deg")
        reach_update(d, s, sigma_deg is not None, self.arrays(), self.rules())
        return self.done.copy()

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The per-run arrays in :data:`TRACKER_ARRAYS` order (the compiled update's state; the
        arrays themselves, updated in place)."""
        return tuple(getattr(self, k) for k in TRACKER_ARRAYS)

    def rules(self) -> tuple[float, float, int, int, int]:
        """The reach rules as the compiled update takes them: (reach_deg, away_deg,
        miss_reset_steps, hold_steps, timeout_steps)."""
        m = self.metrics
        return (float(m.reach_deg), float(m.away_deg), int(m.miss_reset_steps), int(m.hold_steps),
                int(m.timeout_steps))

    def truncate(self) -> np.ndarray:
        """End the target now for runs not done (a phase that ends after a number of steps).

        They become done, not reached, with ``truncated`` True; returns the mask of runs cut.
        """
        cut = ~self.done
        self.truncated |= cut
        self.done |= cut
        return cut

    def restart(self, mask: np.ndarray, goal: str | None = None) -> None:
        """Set a new target for the runs in ``mask`` (B,) bool: their state returns to the start.

        Read their results first; the other runs are untouched. ``goal`` changes their goal.
        """
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != (self.n_runs,):
            raise ValueError(f"mask must have shape ({self.n_runs},), got {mask.shape}")
        if goal is not None:
            self.away[mask] = check_goal(goal) == "away"
        for arr, value in (
            (self.hold, 0), (self.misses, 0), (self.steps, 0), (self.done, False),
            (self.reached, False), (self.truncated, False), (self.last_at_target, False),
            (self.steps_to_reach, np.nan), (self.final_dist_deg, np.nan),
            (self.final_sigma_deg, np.nan), (self._sum_dist_deg, 0.0), (self._sum_sigma_deg, 0.0),
        ):
            arr[mask] = value

    def state_dict(self) -> dict[str, np.ndarray]:
        """Every per-run counter (copies): what a checkpoint needs to continue bit for bit."""
        return {k: getattr(self, k).copy() for k in TRACKER_ARRAYS}

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` (shapes and dtypes must match)."""
        for k in TRACKER_ARRAYS:
            cur = getattr(self, k)
            new = np.asarray(d[k])
            if new.shape != cur.shape:
                raise ValueError(f"tracker state {k}: shape {new.shape}, expected {cur.shape}")
            cur[...] = new

    @property
    def mean_dist_deg(self) -> np.ndarray:
        """Mean of d_total over each run's counted steps (NaN before the first step)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.steps > 0, self._sum_dist_deg / self.steps, np.nan)

    @property
    def mean_sigma_deg(self) -> np.ndarray:
        """Mean of sigma over each run's counted steps (NaN before the first step)."""
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(self.steps > 0, self._sum_sigma_deg / self.steps, np.nan)

    def _check(self, x: np.ndarray, name: str) -> np.ndarray:
        a = np.asarray(x, dtype=np.float64)
        if a.shape != (self.n_runs,):
            raise ValueError(f"{name} must have shape ({self.n_runs},), got {a.shape}")
        return a


# ------------------------------------------------------------------------------ per-target summary
class TargetSummary(NamedTuple):
    """What one target contributes to targets.csv: distance and sigma in [deg]."""

    mean_dist_deg: float | np.ndarray
    sigma_deg: float | np.ndarray


def summarise_target(
    d_total_deg: np.ndarray,
    sigma_deg: np.ndarray,
    how: Literal["final", "mean"] = "final",
) -> TargetSummary:
    """Summarise one target's per-step series (last axis = steps 1..T of that target).

    ``final`` (default): d_total and sigma of the last step, the one on which the target was
    reached (or timed out) -- the error that remains "after the target was reached".
    ``mean``: means over all T steps of the target (dominated by the approach).

    Args:
        d_total_deg: (..., T) mean distance per step in [deg].
        sigma_deg: (..., T) sigma per step in [deg].
        how: ``final`` or ``mean``.
    """
    if how not in SUMMARY_MODES:
        raise SpecError(f"unknown summary {how!r}; allowed: {', '.join(SUMMARY_MODES)}")
    d = np.asarray(d_total_deg, dtype=np.float64)
    s = np.asarray(sigma_deg, dtype=np.float64)
    if d.shape != s.shape or d.ndim == 0 or d.shape[-1] == 0:
        raise ValueError(f"need equal, non-empty (..., T) series, got {d.shape} and {s.shape}")
    if how == "final":
        return TargetSummary(d[..., -1], s[..., -1])
    return TargetSummary(d.mean(axis=-1), s.mean(axis=-1))


def steps_to_reach_field(value: float) -> str:
    """targets.csv text for steps_to_reach: the integer, or empty for a target not reached (NaN)."""
    return "" if not np.isfinite(value) else str(int(value))


# ------------------------------------------------------------------------------ end-effector precision
EE_THRESHOLDS_MM = (50.0, 10.0, 5.0)


def ee_threshold_column(threshold_mm: float) -> str:
    """targets.csv column of the first step from which the EE stays within ``threshold_mm``."""
    return f"ee_within_{threshold_mm:g}mm_step"


EE_THRESHOLD_COLUMNS = [ee_threshold_column(t) for t in EE_THRESHOLDS_MM]


@kernel
def ee_update(err_mm, live, thresholds_mm, steps, settled_step, last_err_mm) -> None:
    """One control step of every run in ``live`` (B,) bool in :class:`EEThresholdTracker` (its
    arrays) with its EE position error ``err_mm`` (B,) [mm]: the step counted; per threshold,
    the stretch within it goes on (or starts at this step), or ends (NaN) when the error is
    outside (a NaN error is outside)."""
    for b in range(err_mm.shape[0]):
        if not live[b]:
            continue
        steps[b] += 1
        for k in range(thresholds_mm.shape[0]):
            if err_mm[b] <= thresholds_mm[k]:
                if np.isnan(settled_step[k, b]):
                    settled_step[k, b] = steps[b]
            else:
                settled_step[k, b] = np.nan
        last_err_mm[b] = err_mm[b]


class EEThresholdTracker:
    """For B runs at once, per end-effector position threshold: the first step of a target from
    which the EE stays within the threshold to the target's last step.

    :meth:`update` counts one control step (the first after the target is set is step 1) with
    each run's EE position error in [mm]; an error <= threshold is within. ``settled_step`` (K, B)
    is the step that started the current unbroken stretch within each threshold, NaN while the EE
    is outside it: read at a target's end, it is the first step after which the EE stayed within
    (NaN if it ended outside). Runs not in ``live`` are left as they are.
    """

    ARRAYS = ("steps", "settled_step", "last_err_mm")

    def __init__(self, n_runs: int, thresholds_mm: Sequence[float] = EE_THRESHOLDS_MM) -> None:
        if n_runs < 1:
            raise ValueError(f"n_runs must be >= 1, got {n_runs}")
        th = np.asarray(thresholds_mm, dtype=np.float64)
        if th.ndim != 1 or th.size == 0 or not np.all(th > 0):
            raise ValueError(f"thresholds_mm must be positive values, got {thresholds_mm}")
        self.n_runs = int(n_runs)
        self.thresholds_mm = th
        self.steps = np.zeros(self.n_runs, dtype=np.int64)
        self.settled_step = np.full((th.size, self.n_runs), np.nan)
        self.last_err_mm = np.full(self.n_runs, np.nan)

    def update(self, pos_err_mm: np.ndarray, live: np.ndarray | None = None) -> None:
        """Count one step of the runs in ``live`` (B,) bool (None: all) with errors (B,) [mm]."""
        err = np.asarray(pos_err_mm, dtype=np.float64)
        if err.shape != (self.n_runs,):
            raise ValueError(f"pos_err_mm must have shape ({self.n_runs},), got {err.shape}")
        live = np.ones(self.n_runs, dtype=bool) if live is None else np.asarray(live, dtype=bool)
        ee_update(err, live, self.thresholds_mm, self.steps, self.settled_step, self.last_err_mm)

    def restart(self, mask: np.ndarray) -> None:
        """A new target for the runs in ``mask`` (B,) bool: they count from step 1 again."""
        mask = np.asarray(mask, dtype=bool)
        self.steps[mask] = 0
        self.settled_step[:, mask] = np.nan
        self.last_err_mm[mask] = np.nan

    def columns(self, b: int) -> dict[str, float]:
        """Run ``b``'s targets.csv fields: the settled step per threshold (NaN: not within)."""
        return {ee_threshold_column(t): float(self.settled_step[k, b])
                for k, t in enumerate(self.thresholds_mm)}

    def state_dict(self) -> dict[str, np.ndarray]:
        """The per-run counters (copies), for a checkpoint."""
        return {k: getattr(self, k).copy() for k in self.ARRAYS}

    def load_state_dict(self, d: dict) -> None:
        """Restore :meth:`state_dict` (shapes must match)."""
        for k in self.ARRAYS:
            cur, new = getattr(self, k), np.asarray(d[k])
            if new.shape != cur.shape:
                raise ValueError(f"EE tracker state {k}: shape {new.shape}, expected {cur.shape}")
            cur[...] = new


def share_within(pos_err_mm: np.ndarray, threshold_mm: float, last: int | None = None) -> float:
    """Share (0-1) of the steps (the ``last`` ones, or all) whose EE error is <= threshold_mm."""
    err = np.asarray(pos_err_mm, dtype=np.float64).reshape(-1)
    if last is not None:
        err = err[-int(last):]
    if err.size == 0:
        return float("nan")
    return float(np.mean(err <= threshold_mm))


HOLD_THRESHOLDS_MM = (1.0, 2.0, 5.0)
HOLD_COLUMNS = ["controller", "seed", "phase", "target_id", "steps", "last_steps", "ee_mm_end",
                "ee_mm_max_last", *[f"share_{t:g}mm" for t in HOLD_THRESHOLDS_MM]]


def hold_shares(steps, poses, fk_matrix, last: int):
    """hold.csv: per target, the share of its last ``last`` steps (all, if fewer) whose EE was
    within 1 / 2 / 5 mm of the target, the largest EE error among them and the error at the end.

    ``steps``, ``poses``: steps.csv and target_poses.csv as tables; ``fk_matrix``: angles (..., n)
    in deg -> tool poses (..., 4, 4) in the base frame (the robot description's FK, the loop's
    own); joints the network does not drive sit at the target's IK angle, as in the loop."""
    import pandas as pd  # deferred: the loop's metrics do not need pandas otherwise

    qcols = [c for c in poses.columns if c.startswith("q") and c.endswith("_deg")]
    pose = {(str(r.phase), int(r.target_id)): r for r in poses.itertuples(index=False)}
    rows = []
    keys = ["controller", "seed", "phase", "target_id"]
    for (ctrl, seed, phase, tid), d in steps.groupby(keys, sort=False):
        p = pose[(str(phase), int(tid))]
        q = d.pivot(index="step", columns="joint", values="angle_deg").sort_index()
        full = np.tile(np.array([getattr(p, c) for c in qcols], dtype=float), (len(q), 1))
        full[:, q.columns.to_numpy(dtype=int)] = q.to_numpy()
        tail = full[-int(last):]
        err = np.linalg.norm(fk_matrix(tail)[:, :3, 3] - np.array([p.x_m, p.y_m, p.z_m]), axis=1)
        err *= 1000.0
        rows.append({"controller": ctrl, "seed": seed, "phase": phase, "target_id": tid,
                     "steps": len(q), "last_steps": len(tail), "ee_mm_end": float(err[-1]),
                     "ee_mm_max_last": float(err.max()),
                     **{f"share_{t:g}mm": share_within(err, t) for t in HOLD_THRESHOLDS_MM}})
    return pd.DataFrame(rows, columns=HOLD_COLUMNS)


def reach_rule_label(metrics: MetricsSpec) -> str:
    """The reach rule a run was scored by, e.g. ``d<5deg hold 100`` (the paper's default)."""
    return f"d<{metrics.reach_deg:g}deg hold {metrics.hold_steps}"



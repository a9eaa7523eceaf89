"""The paper's three reward functions (section II-C), per joint and batched over runs."""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, NamedTuple

import numpy as np

from ..exceptions import SpecError
from ..jit import kernel

RewardKind = Literal["towards", "away", "none"]

# Change in distance (dist - prev_dist, [deg]) -> whether the move earns dopamine; None: never.
_IMPROVES: dict[str, Callable[[np.ndarray, float], np.ndarray] | None] = {
    "towards": lambda change_deg, tol_deg: change_deg < -tol_deg,  # distance shrank
    "away": lambda change_deg, tol_deg: change_deg > tol_deg,  # distance grew
    "none": None,  # no dopamine at all: learning frozen
}
REWARD_KINDS: tuple[str, ...] = tuple(_IMPROVES)
# each reward function's number in the compiled loop (reward_rows)
REWARD_CODE = {kind: i for i, kind in enumerate(REWARD_KINDS)}
_TOWARDS, _AWAY = REWARD_CODE["towards"], REWARD_CODE["away"]  # (constants to the compiler)
TOL_DEG = 1e-9  # a change of distance within +-this is no change (float noise)


class RewardOut(NamedTuple):
    """Dopamine to deliver during the next step, per run and joint."""

    reward_up: np.ndarray  # (B, J) float: level for the reward population of the up action
    reward_down: np.ndarray  # (B, J) float: level for the reward population of the down action
    rewarded: np.ndarray  # (B, J) bool: the move earned dopamine (for either population)
    plastic: np.ndarray  # (B,) bool: False under "none" (weights must stay bit-identical)


def check_reward_kind(kind: str) -> str:
    """Return ``kind`` if it names a reward function, else raise SpecError listing the allowed."""
    if kind not in _IMPROVES:
        raise SpecError(f"unknown reward function {kind!r}; allowed: {', '.join(REWARD_KINDS)}")
    return kind


def compute_reward(
    kind: str,
    prev_dist_deg: np.ndarray,
    dist_deg: np.ndarray,
    s_up: np.ndarray,
    s_down: np.ndarray,
    *,
    level: float = 1.0,
    graded: bool = False,
    graded_scale_deg: float = 1.0,
    tol_deg: float = TOL_DEG,
) -> RewardOut:
    """Reward of the move made in the last cycle, joint by joint.

    A joint's move is rewarded when its distance to target changed the way ``kind`` asks
    (``towards``: ``dist < prev_dist - tol_deg``; ``away``: ``dist > prev_dist + tol_deg``;
    ``none``: never). The dopamine goes to the reward population of the action population
    that won the cycle that produced the move: ``s_up > s_down`` -> ``reward_up``,
    ``s_down > s_up`` -> ``reward_down``, a tie -> neither (the decoder commanded no move).

    Args:
        kind: ``towards``, ``away`` or ``none``.
        prev_dist_deg: (B, J) |theta - theta_target| before the move, against the *current*
            target, in [deg].
        dist_deg: (B, J) the same after the move, in [deg].
        s_up: (B, J) spike count of the up action population in that cycle.
        s_down: (B, J) spike count of the down action population in that cycle.
        level: dopamine level of a rewarded move (binary mode).
        graded: if True the level is ``level * min(1, |change| / graded_scale_deg)``.
        graded_scale_deg: distance change in [deg] that earns the full level (graded mode).
        tol_deg: changes within +-tol_deg count as no change (guards against float noise).
    """
    improves = _IMPROVES[check_reward_kind(kind)]
    prev = np.asarray(prev_dist_deg, dtype=np.float64)
    dist = np.asarray(dist_deg, dtype=np.float64)
    up = np.asarray(s_up)
    down = np.asarray(s_down)
    if not prev.shape == dist.shape == up.shape == down.shape or prev.ndim < 1:
        raise ValueError(
            "prev_dist_deg, dist_deg, s_up, s_down must share one (B, J) shape, got "
            f"{prev.shape}, {dist.shape}, {up.shape}, {down.shape}"
        )
    if improves is None:
        zeros = np.zeros(prev.shape)
        return RewardOut(zeros, zeros.copy(), np.zeros(prev.shape, dtype=bool),
                         np.zeros(prev.shape[:-1], dtype=bool))
    change = dist - prev
    up_won = up > down
    down_won = down > up
    rewarded = improves(change, tol_deg) & (up_won | down_won)
    if graded:
        amount = level * np.minimum(1.0, np.abs(change) / graded_scale_deg)
    else:
        amount = np.full(prev.shape, float(level))
    reward_up = np.where(rewarded & up_won, amount, 0.0)
    reward_down = np.where(rewarded & down_won, amount, 0.0)
    return RewardOut(reward_up, reward_down, rewarded, np.ones(prev.shape[:-1], dtype=bool))


@kernel
def reward_rows(active, codes, prev_dist_deg, dist_deg, s_up, s_down, graded: bool,
                scale_deg: float, reward_up, reward_down) -> None:
    """:func:`compute_reward` (level 1, tolerance :data:`TOL_DEG`) of every run in ``active``
    (B,) bool by its reward function ``codes`` (B,) (:data:`REWARD_CODE`) into its rows of
    ``reward_up`` and ``reward_down`` (B, J), zeros for the other runs, compiled: the same
    numbers as :func:`compute_reward`, bit for bit."""
    for b in range(dist_deg.shape[0]):
        code = codes[b]
        for j in range(dist_deg.shape[1]):
            change = dist_deg[b, j] - prev_dist_deg[b, j]
            up, down = s_up[b, j], s_down[b, j]
            if not active[b]:
                better = False
            elif code == _TOWARDS:
                better = change < -TOL_DEG
            elif code == _AWAY:
                better = change > TOL_DEG
            else:
                better = False
            amount = min(1.0, abs(change) / scale_deg) if graded else 1.0
            reward_up[b, j] = amount if better and up > down else 0.0
            reward_down[b, j] = amount if better and down > up else 0.0

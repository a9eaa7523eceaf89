"""What the loop drives: one cycle of every active run from its angles, targets and rewards.

Every controller has the same ``step`` signature: the paper's spiking networks (numba or NEST
engine, one signature for both), the IK baseline, and :class:`ActionController`, whose moves come
from outside (a Gymnasium agent, a user's own policy).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from .baseline import IKBaselineController


@dataclass
class StepOut:
    """What a controller did in one cycle, per run and joint (inactive runs: zeros)."""

    delta_deg: np.ndarray
    s_up: np.ndarray
    s_down: np.ndarray
    dopamine: np.ndarray
    w_mean_up: np.ndarray
    w_mean_down: np.ndarray


class Controller(Protocol):
    """What the loop drives: one cycle of every active run from its angles, targets and rewards."""

    name: str

    def step(self, active: np.ndarray, angle_deg: np.ndarray, target_deg: np.ndarray,
             reward_up: np.ndarray, reward_down: np.ndarray, plastic: np.ndarray,
             keep_traces: np.ndarray | None = None) -> StepOut:
        """Args: active: (B,) bool; plastic: (B,) or per joint (B, dof) bool; the others
        (B, dof) in [deg] or dopamine levels; keep_traces: (B,) bool, False for a run that never
        learns again (its networks may skip their eligibility traces; None: all keep them)."""


class SNNController:
    """The paper's controller: the per-joint dopamine-STDP networks, on either engine.

    ``networks`` is a :class:`~dreach.snn.batch.RunNetworks` (numba) or a
    :class:`~dreach.snn.nest_backend.NestJointNetworks`; both take the same ``step(...)`` and only
    advance the ``active`` runs' learning (NEST steps every run, waiting ones frozen).
    """

    name = "snn"

    def __init__(self, networks, weights_every: int | None = None, log_weights: bool = True) -> None:
        self.networks = networks
        # weight means for the step log every this many cycles (NaN between): 1 on the numba
        # engine, where they are cheap; the NEST backend asks for fewer (``weights_every``)
        self.weights_every = weights_every or getattr(networks, "weights_every", 1)
        # False: no step log reads them, so they are never computed (NaN)
        self.log_weights = log_weights
        # the weight means of the last read; valid while no cycle learns (only this controller
        # steps its networks while it lives: a stage makes its own)
        self._weight_means: tuple[np.ndarray, np.ndarray] | None = None

    def step(self, active, angle_deg, target_deg, reward_up, reward_down, plastic,
             keep_traces=None) -> StepOut:
        """One cycle of the runs' networks; dtheta = gain * (S_up - S_down)."""
        # counted on the networks' own cycle counter: it goes on across stages and is checkpointed
        log_weights = self.log_weights and self.networks.cycle % self.weights_every == 0
        res = self.networks.step(angle_deg, target_deg, reward_up, reward_down, plastic, active,
                                 keep_traces=keep_traces)
        if self._learned(active, plastic):
            self._weight_means = None
        if log_weights:
            if self._weight_means is None:  # (the arrays are only read: shared by the rows)
                self._weight_means = self.networks.weight_means()
            w_up, w_down = self._weight_means
        else:
            w_up = w_down = np.full(res.delta_deg.shape, np.nan)
        return StepOut(res.delta_deg, res.s_up, res.s_down, res.dopamine.sum(axis=-1), w_up, w_down)

    @staticmethod
    def _learned(active, plastic) -> bool:
        """Whether a cycle with these ``active`` runs and ``plastic`` networks ((B,) or (B, J))
        could change a weight."""
        pl = np.asarray(plastic, dtype=bool)
        return bool(pl.any() if active is None else pl[np.asarray(active, dtype=bool)].any())

    def pathway_means(self, active: np.ndarray) -> np.ndarray:
        """(B, dof, 4) mean weight of each sensory -> action pathway after the last cycle
        (inactive runs: zeros)."""
        return self.networks.pathway_means(active)


class IKController:
    """The classical baseline (paper's contrast): IK per target, each joint moved toward its IK
    angle at the arm's top speed (:class:`dreach.loop.baseline.IKBaselineController`)."""

    name = "ik"

    def __init__(self, max_step_deg: float) -> None:
        self.baseline = IKBaselineController(max_step_deg)

    def step(self, active, angle_deg, target_deg, reward_up, reward_down, plastic,
             keep_traces=None) -> StepOut:
        """One speed-limited step toward the IK solution (no network, no learning)."""
        delta = self.baseline.act(angle_deg, target_deg) - angle_deg
        zeros = np.zeros_like(delta)
        return StepOut(delta, zeros.astype(np.int64), zeros.astype(np.int64), zeros, zeros, zeros)


class ActionController:
    """Moves set from outside before each cycle (an RL agent, a user's policy): ``set_action``
    takes (B, dof) joint deltas [deg per cycle]; no network, no learning."""

    name = "action"

    def __init__(self, n_runs: int, dof: int) -> None:
        self.delta_deg = np.zeros((n_runs, dof))

    def set_action(self, delta_deg: np.ndarray) -> None:
        """The next cycle's (B, dof) joint deltas [deg]."""
        self.delta_deg[...] = delta_deg

    def step(self, active, angle_deg, target_deg, reward_up, reward_down, plastic,
             keep_traces=None) -> StepOut:
        """The set deltas for the active runs (zeros elsewhere)."""
        delta = np.where(np.asarray(active, dtype=bool)[:, None], self.delta_deg, 0.0)
        zeros = np.zeros_like(delta)
        return StepOut(delta, zeros.astype(np.int64), zeros.astype(np.int64), zeros, zeros, zeros)

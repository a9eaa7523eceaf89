"""A trained network as a policy for any loop: joint angles and target angles in, Δθ out.

:class:`SNNPolicy` holds one run's per-joint networks (numba engine). Each call simulates one
network cycle (``network.step_ms``, 150 ms by default) and returns Δθ = gain·(S_up − S_down) per
joint in degrees. Learning is frozen (no dopamine, weights bit-for-bit constant) unless
``learning=True``, when the call takes the dopamine levels earned by the previous move.

A loop whose step is not the network's cycle: call the policy once per ``period_ms`` of the
loop's time and spread the returned Δθ over the loop steps of that period (Δθ · dt / period_ms
per step of dt ms); calling it every step of a faster loop instead makes the arm
``period_ms / dt`` times faster than the network learned it.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .. import checks
from ..exceptions import DreachError, WeightsError
from ..files.io import MAX_JSON_DEPTH, json_depth, read_npz
from ..snn.batch import RunNetworks, split_state
from ..snn.checkpoint import LOOP_RULE_FIELDS, stored_preset
from ..spec import NetworkSpec
from .build import load_weight_arrays

__all__ = ["SNNPolicy", "Weights", "load_weights"]


class Weights:
    """A ``weights.npz`` read without its spec: the network spec stored in it, the runs' seeds and
    their joint count, and the arrays (``state``)."""

    def __init__(self, state: dict[str, np.ndarray], source: str = "weights") -> None:
        if not isinstance(source, str):
            raise WeightsError(f"source: {checks.shown(source)}; allowed: a name for messages")
        if not isinstance(state, Mapping):
            raise WeightsError(f"{source}: got {checks.shown(state)}; allowed: the arrays of a "
                               "weights.npz (a dict, as a result's weights)")
        try:
            text = str(np.asarray(state["spec"]))
            if json_depth(text) > MAX_JSON_DEPTH:
                raise WeightsError(f"{source}: spec: JSON nested deeper than {MAX_JSON_DEPTH} levels; "
                                   "not a weights file dreach wrote")
            fields = json.loads(text)
            if not isinstance(fields, dict):
                raise TypeError
            n_runs, n_joints = (int(x) for x in np.asarray(state["shape"]).reshape(-1))
            seeds = [int(x) for x in np.asarray(state["seeds"]).reshape(-1)]
        except (KeyError, ValueError, TypeError):
            raise WeightsError(f"{source}: not a dreach weights file (no spec, shape and seeds "
                               "arrays)") from None
        try:
            # every field as stored (graded_state left out means none), under the preset that ran
            self.network = NetworkSpec.model_validate(
                {"graded_state": None, **{k: v for k, v in fields.items() if k not in LOOP_RULE_FIELDS},
                 "preset": stored_preset(fields)})
        except ValueError as exc:
            raise WeightsError(f"{source}: its stored network spec does not validate "
                               f"({str(exc).splitlines()[0]})") from None
        self.state, self.source = state, source
        self.n_runs, self.n_joints, self.seeds = n_runs, n_joints, seeds

    def run(self, index: int = 0) -> dict[str, np.ndarray]:
        """The arrays of run ``index`` alone (a one-run checkpoint)."""
        if not 0 <= index < self.n_runs:
            raise DreachError(f"run: {index} is not a run of {self.source}; allowed: "
                              f"0-{self.n_runs - 1}")
        return split_state(self.state, self.n_runs, self.n_joints)[index]

    def __repr__(self) -> str:
        return f"Weights({self.source!r}, runs={self.n_runs}, joints={self.n_joints})"


def load_weights(path: str | Path) -> Weights:
    """Read a ``weights.npz`` (read only); WeightsError naming the file if it is not one."""
    return Weights(read_npz(checks.path(path, "path", WeightsError), "weights checkpoint"), str(path))


class SNNPolicy:
    """One run's per-joint dopamine-STDP networks as a policy: ``policy(angle_deg, target_deg)``
    -> Δθ [deg] per joint for one network cycle.

    Build it from a weights file (:meth:`from_weights`), from a spec (:meth:`from_spec`, untrained)
    or from a network spec and joint count. ``seed`` keys the networks' random numbers (any seed
    works with any weights); :meth:`reset` starts the networks afresh (cycle 0, nothing in flight)
    holding the current weights.

    ``batch=N``: N copies of the networks (seeds ``seed``, ``seed + 1``, ...), one per arm, all
    stepped in one engine call: the policy then takes and returns (N, n_joints) arrays (a vector
    env's observations); each copy learns on its own when ``learning``.
    """

    def __init__(self, network: NetworkSpec, n_joints: int, *, seed: int = 0,
                 weights: dict[str, np.ndarray] | None = None, learning: bool = False,
                 batch: int | None = None, source: str = "weights") -> None:
        if not isinstance(network, NetworkSpec):
            raise DreachError(f"network: got {type(network).__name__}; allowed: a NetworkSpec "
                              "(spec.network, or Weights.network)")
        checks.integer(n_joints, "n_joints", 1, MAX_JOINTS)
        if batch is not None:
            checks.integer(batch, "batch (None: one arm)", 1, MAX_BATCH)
        checks.integer(seed, "seed", 0, MAX_SEED)
        self.network, self.n_joints, self._learning = network, int(n_joints), bool(learning)
        self.batch = None if batch is None else int(batch)
        # the shape a call takes and the engine's (runs, joints)
        self._shapes = ((self.n_joints,) if self.batch is None else (self.batch, self.n_joints),
                        (self._n, self.n_joints))
        self.period_ms = network.step_ms
        self._seed = int(seed)
        self._build(self._tiled(weights) if weights is not None else None, source)

    @classmethod
    def from_weights(cls, path: str | Path | Weights | dict, *, run: int = 0, seed: int | None = None,
                     learning: bool = False, batch: int | None = None) -> SNNPolicy:
        """The networks of run ``run`` of a weights file (a path, :class:`Weights`, or the
        ``weights`` arrays of a result); ``seed`` defaults to that run's own; ``batch``: that
        many copies, one per arm (see the class docstring)."""
        if isinstance(path, Weights):
            w = path
        elif isinstance(path, dict):
            w = Weights(path)
        elif isinstance(path, (str, Path)):
            w = load_weights(path)
        else:
            raise WeightsError(f"weights: got {type(path).__name__}; allowed: a weights.npz path, "
                               "a Weights or the weights of a result")
        checks.integer(run, "run", 0, MAX_RUNS)
        weights = w.run(run)  # checks the run index
        return cls(w.network, w.n_joints, seed=w.seeds[run] if seed is None else seed,
                   weights=weights, learning=learning, batch=batch, source=w.source)

    @classmethod
    def from_spec(cls, spec, *, seed: int = 0, learning: bool = True,
                  batch: int | None = None) -> SNNPolicy:
        """Untrained networks of an :class:`~dreach.spec.ExperimentSpec` (its ``robot.dof``
        joints), learning on by default."""
        if not hasattr(spec, "network") or not hasattr(spec, "robot"):
            raise DreachError(f"spec: got {type(spec).__name__}; allowed: an ExperimentSpec "
                              "(dreach.load_spec)")
        return cls(spec.network, spec.robot.dof, seed=seed, learning=learning, batch=batch)

    @property
    def _n(self) -> int:
        return 1 if self.batch is None else self.batch

    def _tiled(self, weights: dict) -> dict:
        """A one-run checkpoint's weights for every copy of the batch."""
        if self._n == 1:
            return weights
        try:
            w = np.asarray(weights["w"])
        except (KeyError, TypeError):
            raise WeightsError("weights: no w array (not a dreach weights checkpoint)") from None
        return {**weights, "w": np.concatenate([w] * self._n, axis=0),
                "shape": np.array([self._n, self.n_joints], dtype=np.int64)}

    def _build(self, weights: dict | None, source: str = "weights") -> None:
        seeds = [self._seed + b for b in range(self._n)]
        self.networks = RunNetworks(self.network, self._n, self.n_joints, seeds)
        if weights is not None:
            load_weight_arrays(self.networks, weights, source)

    def reset(self, seed: int | None = None) -> None:
        """Fresh networks (cycle 0, no traces, nothing in flight) holding the current weights;
        ``seed``: a new seed for their random numbers."""
        if seed is not None:
            self._seed = checks.integer(seed, "seed", 0, MAX_SEED)
        self._build({k: v for k, v in self.networks.state_dict().items()})

    @property
    def learning(self) -> bool:
        """Whether calls take dopamine and change the weights. Frozen networks drop their
        eligibility traces (same spikes, less work), so turning learning on restarts them
        (:meth:`reset`) with their weights."""
        return self._learning

    @learning.setter
    def learning(self, on: bool) -> None:
        if bool(on) and not self._learning:
            self._learning = True
            self.reset()
        self._learning = bool(on)

    @property
    def weights(self) -> np.ndarray:
        """(n_joints, 2 N_s, 2 N_a) sensory -> action weights [pA] ((batch, n_joints, ...) with
        a batch)."""
        w = self.networks.weights()
        return w[0] if self.batch is None else w

    def state_dict(self) -> dict[str, np.ndarray]:
        """The networks' checkpoint (what ``weights.npz`` holds for one run; a batch: one run
        per copy)."""
        return self.networks.state_dict()

    def __call__(self, angle_deg, target_deg, reward_up=None, reward_down=None) -> np.ndarray:
        """One network cycle: (n_joints,) angles and targets [deg] -> (n_joints,) Δθ [deg]
        ((batch, n_joints) each with a batch).

        With ``learning`` the dopamine levels in [0, 1] earned by the previous move go to the
        reward populations of up and of down (None: none); frozen, rewards must be None.
        """
        shape, flat = self._shapes
        angle = _joint_array("angle_deg", angle_deg, shape).reshape(flat)
        target = _joint_array("target_deg", target_deg, shape).reshape(flat)
        if self.learning:
            r_up = _reward("reward_up", reward_up, shape).reshape(flat)
            r_down = _reward("reward_down", reward_down, shape).reshape(flat)
            res = self.networks.step(angle, target, r_up, r_down, np.ones(self._n, dtype=bool))
        elif reward_up is not None or reward_down is not None:
            raise DreachError("reward_up, reward_down: a frozen policy takes no reward; build it "
                              "with learning=True to learn")
        else:  # no dopamine, weights frozen, traces dropped (the same spikes, less work)
            res = self.networks.step(angle, target, np.zeros(flat), np.zeros(flat),
                                     np.zeros(self._n, dtype=bool),
                                     keep_traces=np.zeros(self._n, dtype=bool))
        return res.delta_deg[0].copy() if self.batch is None else res.delta_deg.copy()


MAX_BATCH = 4096
MAX_RUNS = 2**31 - 1  # a run index (Weights.run says which exist)
MAX_JOINTS = 4096  # the longest generated chain
MAX_SEED = 2**63 - 1 - MAX_BATCH  # the copies' seeds, seed + b, stay int64


def _joint_array(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise DreachError(f"{name}: expected {shape} numbers [deg], got {type(value).__name__}") from None
    if arr.shape != shape:
        raise DreachError(f"{name}: shape {arr.shape}; allowed: {shape}, one angle [deg] per joint"
                          + (" and arm" if len(shape) == 2 else ""))
    if not np.isfinite(arr).all():
        raise DreachError(f"{name}: holds NaN or inf; allowed: finite angles [deg]")
    return arr


def _reward(name: str, value, shape: tuple[int, ...]) -> np.ndarray:
    if value is None:
        return np.zeros(shape)
    try:  # a number stands for every joint (and arm)
        arr = np.broadcast_to(np.asarray(value, dtype=np.float64), shape)
    except (TypeError, ValueError):
        arr = np.empty(0)
    if arr.shape != shape or not np.all(np.isfinite(arr)) or arr.min() < 0.0 or arr.max() > 1.0:
        raise DreachError(f"{name}: allowed: a number or {shape} numbers in [0, 1] (dopamine "
                          "levels)")
    return np.array(arr)

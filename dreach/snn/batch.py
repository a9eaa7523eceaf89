"""B independent runs behind the batched engine's interface, each with its own cycle counter.

A run's random numbers are keyed by (seed, joint, cycle) and its cycle counter is its own, so
a run that waits (it finished its phases before its batch-mates) is simply not stepped: its rows,
its state and its checkpoint are then a function of (spec, seed) alone, whatever runs beside it.

A checkpoint of B runs is the engines' state dicts stacked along the network axis
(``g = run * n_joints + joint``, the batched engine's layout) plus ``run_cycles`` (each run's own
cycle counter), so ``JointNetworks.load`` still reads it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..exceptions import WeightsError
from .coding import StepResult
from .network import JointNetworks

HEADER_KEYS = ("seeds", "shape", "cycle", "run_cycles")
PER_RUN = "per_run/"  # prefix of engine values that differ between runs and have no network axis


def combine_states(states: Sequence[dict], n_joints: int) -> dict[str, np.ndarray]:
    """One checkpoint dict from per-run engine state dicts (see the module docstring)."""
    out: dict[str, np.ndarray] = {}
    for key in states[0]:
        if key == "run_cycles":
            continue  # rebuilt below from each run's cycle
        arrays = [np.asarray(s[key]) for s in states]
        if key == "seeds":
            out[key] = np.concatenate(arrays)
        elif key == "shape":
            out[key] = np.array([len(states), n_joints], dtype=np.int64)
        elif key == "cycle":
            out[key] = np.array(max(int(a) for a in arrays), dtype=np.int64)
        elif arrays[0].ndim >= 1 and arrays[0].shape[0] == n_joints:
            out[key] = np.concatenate(arrays, axis=0)
        elif all(a.shape == arrays[0].shape and np.array_equal(a, arrays[0]) for a in arrays):
            out[key] = arrays[0]
        elif all(a.shape == arrays[0].shape for a in arrays):  # a per-run value (a flag, a counter)
            out[key] = arrays[0]
            out[f"{PER_RUN}{key}"] = np.stack(arrays)
        else:
            raise ValueError(f"engine state {key!r} is neither per network nor shared by the runs")
    out["run_cycles"] = np.array([int(np.asarray(s["cycle"])) for s in states], dtype=np.int64)
    return out


def split_state(d: dict, n_runs: int, n_joints: int) -> list[dict[str, np.ndarray]]:
    """Per-run engine state dicts from a checkpoint of ``n_runs`` runs (WeightsError if it is not)."""
    try:
        shape = tuple(int(x) for x in np.asarray(d["shape"]).reshape(-1))
        seeds = np.asarray(d["seeds"]).reshape(-1)
        cycle = int(np.asarray(d["cycle"]))
        cycles = np.asarray(d.get("run_cycles", np.full(n_runs, cycle)), dtype=np.int64).reshape(-1)
    except (KeyError, TypeError, ValueError):
        raise WeightsError("checkpoint: shape, seeds and cycle must be integer arrays "
                           "(shape (2,), (n_runs,) and a scalar)") from None
    if shape != (n_runs, n_joints) or seeds.shape != (n_runs,) or cycles.shape != (n_runs,):
        raise WeightsError(f"checkpoint: shape (n_runs, n_joints) {shape} with {seeds.size} seeds "
                           f"does not match {(n_runs, n_joints)}")
    if np.any(cycles < 0):
        raise WeightsError("checkpoint: run_cycles must be >= 0")
    g = n_runs * n_joints
    out = []
    for b in range(n_runs):
        part: dict[str, np.ndarray] = {}
        for key, value in d.items():
            arr = np.asarray(value)
            if key in HEADER_KEYS or key.startswith(PER_RUN):
                continue
            if f"{PER_RUN}{key}" in d:
                part[key] = np.asarray(d[f"{PER_RUN}{key}"])[b]
                continue
            part[key] = arr[b * n_joints:(b + 1) * n_joints] if arr.ndim >= 1 and arr.shape[0] == g \
                else arr
        part["seeds"] = seeds[b:b + 1]
        part["shape"] = np.array([1, n_joints], dtype=np.int64)
        part["cycle"] = np.array(int(cycles[b]), dtype=np.int64)
        part["run_cycles"] = cycles[b:b + 1].copy()
        out.append(part)
    return out


class RunNetworks:
    """Every run's per-joint networks behind one interface: ``step(..., active=mask)`` advances only
    the runs in ``active``; the others keep their state and cycle counter untouched.

    The runs share one engine (their networks fill the kernel's SIMD lanes) whenever the network
    allows runs at different cycles in one engine (:attr:`JointNetworks.steps_apart_ok`, every
    preset); otherwise each run gets an engine of its own. A run's rows, state and checkpoint are
    the same either way, and the same as when it runs alone.
    """

    def __init__(self, net, n_batch: int, n_joints: int, seeds: Sequence[int]) -> None:
        self.net = net
        self.n_batch, self.n_joints = int(n_batch), int(n_joints)
        if len(seeds) != n_batch:
            raise ValueError(f"need one seed per run ({n_batch}), got {len(seeds)}")
        shared = JointNetworks(net, n_batch, n_joints, list(seeds))
        if shared.steps_apart_ok:
            self.shared, self.engines = shared, None
            self.seeds = shared.seeds
        else:
            self.shared = None
            self.engines = [JointNetworks(net, 1, n_joints, [s]) for s in seeds]
            self.seeds = np.concatenate([e.seeds for e in self.engines])

    def step(self, angle_deg, target_deg, reward_up, reward_down, plastic, active=None, *,
             keep_traces=None) -> StepResult:
        """One cycle of every active run; inactive runs return zero counts
        (``keep_traces``: see :meth:`JointNetworks.step`)."""
        b_, j_ = self.n_batch, self.n_joints
        active = np.ones(b_, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        plastic = np.asarray(plastic, dtype=bool)  # (B,) or per joint (B, J)
        if self.shared is not None:
            on = active[:, None] if plastic.ndim == 2 else active
            return self.shared.step(angle_deg, target_deg, reward_up, reward_down, plastic & on,
                                    active, keep_traces=keep_traces)
        s_up = np.zeros((b_, j_), dtype=np.int64)
        s_down = np.zeros((b_, j_), dtype=np.int64)
        delta = np.zeros((b_, j_))
        sign = np.zeros((b_, j_), dtype=np.int8)
        dopa = np.zeros((b_, j_, 2))
        for b in np.flatnonzero(active):
            sl = slice(b, b + 1)
            res = self.engines[b].step(np.asarray(angle_deg)[sl], np.asarray(target_deg)[sl],
                                       np.asarray(reward_up)[sl], np.asarray(reward_down)[sl],
                                       plastic[sl],
                                       keep_traces=None if keep_traces is None else
                                       np.asarray(keep_traces, dtype=bool)[sl])
            s_up[b], s_down[b], delta[b], sign[b], dopa[b] = (res.s_up[0], res.s_down[0],
                                                              res.delta_deg[0], res.sign[0],
                                                              res.dopamine[0])
        return StepResult(s_up, s_down, delta, sign, dopa)

    @property
    def cycle(self) -> int:
        """The most cycles any run has done."""
        if self.shared is not None:
            return self.shared.cycle
        return max(e.cycle for e in self.engines)

    def weights(self) -> np.ndarray:
        """(n_batch, n_joints, 2 N_s, 2 N_a) weights."""
        if self.shared is not None:
            return self.shared.weights()
        return np.concatenate([e.weights() for e in self.engines], axis=0)

    def weight_means(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean weight onto up and onto down, each (n_batch, n_joints)."""
        if self.shared is not None:
            return self.shared.weight_means()
        means = [e.weight_means() for e in self.engines]
        return np.concatenate([m[0] for m in means]), np.concatenate([m[1] for m in means])

    def pathway_means(self, active=None) -> np.ndarray:
        """(n_batch, n_joints, 4) mean weight of each sensory -> action pathway
        (:meth:`JointNetworks.pathway_means`) of the ``active`` runs (the others: zeros)."""
        rows = np.ones(self.n_batch, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        if self.shared is not None:
            return self.shared.pathway_means(rows)
        out = np.zeros((self.n_batch, self.n_joints, 4))
        for b in np.flatnonzero(rows):
            out[b] = self.engines[b].pathway_means()[0]
        return out

    def population_counts(self) -> np.ndarray:
        """(n_batch, n_joints, 8) spikes per population in each run's last cycle."""
        if self.shared is not None:
            return self.shared.population_counts()
        return np.concatenate([e.population_counts() for e in self.engines], axis=0)

    def state_dict(self) -> dict[str, np.ndarray]:
        """The runs' states as one checkpoint dict (the layout of :func:`combine_states`)."""
        if self.shared is not None:
            return self.shared.state_dict()
        return combine_states([e.state_dict() for e in self.engines], self.n_joints)

    def load_state_dict(self, d) -> None:
        """Restore every run from a checkpoint of this many runs (bit-exact)."""
        parts = split_state(d, self.n_batch, self.n_joints)  # checks the header
        if self.shared is not None:
            engines, parts = [self.shared], [d]
        else:
            engines = self.engines
        for engine, part in zip(engines, parts, strict=True):
            try:
                engine.load_state_dict(part)
            except WeightsError:
                raise
            except (TypeError, ValueError, KeyError) as exc:
                raise WeightsError(f"checkpoint: arrays do not fit this network ({exc})") from None

"""What one ``bench-realtime`` run measures, checked once, and the order its rows run in."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numba

from ..exceptions import DreachError
from ..spec import CHAIN_MAX_DOF, NETWORK_PRESETS, UR5_DOF, NetworkSpec, RobotSpec

BACKENDS = ("numba", "nest")
LOOPS = ("snn", "full")
SUBTRACT_NEURONS = 9  # the STICK subtract block of one joint


@dataclass(frozen=True)
class BenchConfig:
    """What one ``bench-realtime`` run measures.

    ``breakdown``: also time each numba ``snn`` row's network with parts switched off (sources
    silent, sources drawn but without effect, learning frozen) to split its cycle into phases.
    ``floor``: also time the kernel's neuron update and Poisson draw alone (:mod:`.floor`).
    ``policy``: also time calls of a 7-joint ``SNNPolicy`` against that floor (:mod:`.policy_call`).
    """

    dofs: tuple[int, ...] = (1, 2, 4, 6, 8, 13, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096)
    backends: tuple[str, ...] = BACKENDS
    threads: tuple[int, ...] = (1, 2)
    loops: tuple[str, ...] = ("snn",)
    cycles: int = 20
    warmup: int = 3
    max_cycle_s: float = 2.0
    max_build_s: float = 120.0
    seed: int = 0
    presets: tuple[str, ...] = ("paper",)
    breakdown: bool = False
    floor: bool = True
    policy: bool = True

    def check(self) -> BenchConfig:
        """Raise DreachError naming the option when a value is out of range."""
        bad = [d for d in self.dofs if not 1 <= d <= CHAIN_MAX_DOF]
        if not self.dofs or bad:
            raise DreachError(f"bench-realtime: --dof: values must be 1-{CHAIN_MAX_DOF}, got {bad}")
        for name, values, allowed in (("--backend", self.backends, BACKENDS),
                                      ("--loop", self.loops, LOOPS),
                                      ("--preset", self.presets, tuple(NETWORK_PRESETS))):
            unknown = [v for v in values if v not in allowed]
            if not values or unknown:
                raise DreachError(
                    f"bench-realtime: {name}: unknown {unknown}; allowed: {', '.join(allowed)}"
                )
        for name, values in (("--dof", self.dofs), ("--backend", self.backends),
                             ("--threads", self.threads), ("--loop", self.loops),
                             ("--preset", self.presets)):
            if len(set(values)) != len(values):
                raise DreachError(f"bench-realtime: {name}: a value appears twice in {list(values)}")
        top = min(os.cpu_count() or 1, numba.config.NUMBA_NUM_THREADS)
        if not self.threads or min(self.threads) < 1 or max(self.threads) > top:
            raise DreachError(
                f"bench-realtime: --threads: values must be 1-{top} (cores here), got {list(self.threads)}")
        if not 1 <= self.cycles <= 100_000 or not 0 <= self.warmup <= 100_000:
            raise DreachError(f"bench-realtime: --cycles must be 1-100000 and --warmup 0-100000, got "
                              f"{self.cycles} and {self.warmup}")
        if not self.max_cycle_s > 0 or not self.max_build_s > 0:
            raise DreachError("bench-realtime: --max-cycle-s and --max-build-s must be > 0")
        if not 0 <= self.seed <= 2**63 - 1:
            raise DreachError(f"bench-realtime: --seed: allowed 0-{2**63 - 1} (int64), got {self.seed}")
        return self

    def as_dict(self) -> dict:
        """The options as plain JSON values (tuples as lists), for ``bench.json``."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self.__dict__.items()}


def parse_list(text: str, option: str, kind: type = str) -> tuple:
    """``"1,2,4"`` -> ``(1, 2, 4)``; raises DreachError naming ``option`` on a bad item."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    try:
        return tuple(kind(t) for t in items)
    except ValueError:
        raise DreachError(f"bench-realtime: {option}: expected a comma list of {kind.__name__}, "
                          f"got {text!r}") from None


def plan(config: BenchConfig) -> list[tuple[int, str, int, str, str]]:
    """The run order (dof, loop, threads, preset, backend): backends innermost, alternating
    A B A B, and the presets next, so that every ratio the goals take is measured side by side."""
    return [(d, lp, t, p, b) for d in config.dofs for lp in config.loops for t in config.threads
            for p in config.presets for b in config.backends]


def robot_for(dof: int) -> RobotSpec:
    """The UR5 up to 6 driven joints, a generated chain beyond."""
    return RobotSpec(kind="ur5", dof=dof) if dof <= UR5_DOF else RobotSpec(kind="chain", dof=dof)


def network_sizes(net: NetworkSpec) -> tuple[int, int]:
    """(neurons, plastic synapses) of one joint: 2 sensory, 2 action, 2 reward populations and
    the subtract block; sensory -> action all-to-all plastic."""
    p = net.populations
    n_sensory, n_action = 2 * p.sensory, 2 * p.action
    return n_sensory + n_action + 2 * p.reward + SUBTRACT_NEURONS, n_sensory * n_action


def poisson_sources(net: NetworkSpec) -> int:
    """Poisson sources of one joint: one per iaf neuron (sensory, action and reward)."""
    p = net.populations
    return 2 * (p.sensory + p.action + p.reward)

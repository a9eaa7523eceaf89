"""Fakes shared by the bench tests: an engine with fixed spike counts whose cycles cost COST_S
per joint on a fake clock, and the CLI run in a subprocess."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import NamedTuple

import numpy as np

ROOT = Path(__file__).resolve().parents[2]


MHZ = 2000.0  # the fake clock of these tests


class _Result(NamedTuple):
    s_up: np.ndarray
    s_down: np.ndarray
    delta_deg: np.ndarray
    sign: np.ndarray
    dopamine: np.ndarray


class FakeClock:
    """Stands in for ``time`` in :mod:`dreach.bench.measure`: only fake engines advance it."""

    def __init__(self) -> None:
        self.t = 0.0

    def perf_counter(self) -> float:
        return self.t


# Cost of one cycle per joint of the fake engine, by what is switched on (seconds).
COST_S = {"full": 0.010, "frozen": 0.008, "undriven": 0.005, "silent": 0.002}


class FakeNetworks:
    """The engine API (constructor, step, population_counts, weight_means) with fixed spike
    counts per joint and cycle: 30 smaller, 60 up, 40 down, 5 reward_up, 1 output+. On the fake
    clock a cycle costs COST_S per joint by the variant the spec and ``plastic`` make."""

    built: list = []
    specs: list = []
    seen: set = set()  # (variant, learning on) of every step
    clock: FakeClock | None = None

    def __init__(self, net, n_batch, n_joints, seeds):
        self.net, self.shape = net, (n_batch, n_joints)
        self.calls = 0
        FakeNetworks.built.append(n_joints)
        FakeNetworks.specs.append(net)

    def variant(self, plastic) -> str:
        if self.net.state_drive.rate_hz == 0.0:
            return "silent"
        if self.net.state_drive.weight_pa == 0.0:
            return "undriven"
        return "full" if np.all(plastic) else "frozen"

    @property
    def cycle(self) -> int:
        return self.calls

    def step(self, angle_deg, target_deg, reward_up, reward_down, plastic, active=None, *,
             keep_traces=None):
        # plastic per run, or per joint (rest_after_hold_steps, preset dreach)
        assert np.shape(angle_deg) == self.shape and np.shape(plastic) in ((self.shape[0],), self.shape)
        self.calls += 1
        FakeNetworks.seen.add((self.variant(plastic), bool(np.all(plastic))))
        if self.clock is not None:
            self.clock.t += COST_S[self.variant(plastic)] * self.shape[1]
        up, down = np.full(self.shape, 60), np.full(self.shape, 40)
        return _Result(up, down, self.net.gain_deg_per_spike * (up - down),
                       np.ones(self.shape, np.int8), np.zeros(self.shape + (2,)))

    def population_counts(self):
        """smaller, greater, up, down, reward_up, reward_down, output+, output- per joint."""
        return np.broadcast_to(np.array([30, 0, 60, 40, 5, 0, 1, 0]), self.shape + (8,))

    def weight_means(self):
        return np.full(self.shape, 20.0), np.full(self.shape, 20.0)

    def pathway_means(self, active=None):
        return np.full(self.shape + (4,), 20.0)


def run_cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "dreach.cli", *args], capture_output=True,
                          text=True, cwd=ROOT, timeout=timeout)

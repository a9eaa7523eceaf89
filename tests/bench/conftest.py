"""Fixtures of the bench tests."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from dreach.bench import machine, measure

from .fakes import MHZ, FakeClock, FakeNetworks


@pytest.fixture
def clock(monkeypatch):
    """A deterministic clock for the measurement and a known CPU clock of MHZ."""
    fake = FakeClock()
    monkeypatch.setattr(measure, "time", SimpleNamespace(perf_counter=fake.perf_counter,
                                                         process_time=fake.perf_counter))
    monkeypatch.setattr(machine, "cpu_clock", lambda: {"mhz": MHZ, "source": "test"})
    FakeNetworks.clock = fake
    yield fake
    FakeNetworks.clock = None

"""The law of the Poisson sources at the rates the network uses: iid Poisson(lam) counts per step.

Drawn with ``rng.draw_source_counts`` (the very counts the engine adds in-kernel, checked in
test_kernels.py). Each test states its tolerance: chi-square p-values above 1e-4 (a correct
generator fails one such test in 10,000 runs), correlations within 5 standard errors.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from dreach.snn import rng

N_STEPS = 1500
SIZES = [20, 20, 20, 20, 10, 10]
# lam per step of the defaults: state drive 2000 Hz, exploration up to 2000 Hz (mean 1000),
# reward drive 300 Hz (all x 0.1 ms)
RATES = {"state": 0.2, "exploration": 0.1, "reward": 0.03}


def _counts(lam_step: float, seeds=(0,), n_joints: int = 2, cycles: int = 4) -> np.ndarray:
    """(runs, joints, cycles, 20 neurons, steps) counts of population 0 at ``lam_step``."""
    lam = np.zeros((len(seeds) * n_joints, 6))
    lam[:, 0] = lam_step
    out = [rng.draw_source_counts(list(seeds), n_joints, c, N_STEPS, lam, SIZES)[:, :20]
           for c in range(cycles)]
    return np.stack(out, axis=1).reshape(len(seeds), n_joints, cycles, 20, N_STEPS)


def _chi2_sf(x: float, dof: int) -> float:
    """Upper tail of the chi-square distribution (Wilson-Hilferty; exact enough for p ~ 1e-4)."""
    z = ((x / dof) ** (1 / 3) - (1 - 2 / (9 * dof))) / math.sqrt(2 / (9 * dof))
    return 0.5 * math.erfc(z / math.sqrt(2))


def _chi2_against(observed: np.ndarray, probs: np.ndarray, min_expected: float = 5.0) -> float:
    """p-value of observed bin counts against probabilities (small bins pooled into the last)."""
    n = observed.sum()
    exp = probs * n
    keep = np.flatnonzero(exp >= min_expected)
    last = keep[-1]
    obs_b = np.append(observed[:last], observed[last:].sum())
    exp_b = np.append(exp[:last], n - exp[:last].sum())
    stat = float(((obs_b - exp_b) ** 2 / exp_b).sum())
    return _chi2_sf(stat, len(obs_b) - 1)


@pytest.mark.parametrize("name", list(RATES))
def test_counts_per_step_are_poisson(name):
    """The histogram of counts per neuron and step matches Poisson(lam) (chi-square p > 1e-4),
    and its mean and variance equal lam within 5 standard errors."""
    lam = RATES[name]
    x = _counts(lam, seeds=(0, 1), cycles=6).ravel()
    k = np.arange(12)
    probs = np.exp(-lam) * lam ** k / np.array([math.factorial(int(i)) for i in k])
    probs[-1] = 1.0 - probs[:-1].sum()
    observed = np.bincount(np.minimum(x, 11), minlength=12).astype(float)
    assert _chi2_against(observed, probs) > 1e-4
    n = x.size
    assert abs(x.mean() - lam) < 5 * math.sqrt(lam / n)
    assert abs(x.var() - lam) < 5 * lam * math.sqrt(2.0 / n) + 5 * math.sqrt(lam / n)


@pytest.mark.parametrize("name", ["state", "exploration"])
def test_gaps_between_nonzero_steps_are_geometric(name):
    """Steps between a neuron's nonzero steps follow the geometric law of p = 1 - e^-lam: the
    grid version of exponential inter-event times (chi-square p > 1e-4)."""
    lam = RATES[name]
    c = _counts(lam, seeds=(3,), cycles=6)
    # one long train per neuron: cycles concatenated (the streams continue across cycles)
    trains = np.moveaxis(c[0], 1, 2).reshape(c.shape[1], 20, -1)  # (joints, neurons, steps)
    gaps = []
    for tr in trains.reshape(-1, trains.shape[-1]):
        idx = np.flatnonzero(tr)
        gaps.append(np.diff(idx))
    gaps = np.concatenate(gaps)
    p = 1.0 - math.exp(-lam)
    kmax = 60
    g = np.arange(1, kmax + 1)
    probs = p * (1 - p) ** (g - 1)
    probs[-1] = (1 - p) ** (kmax - 1)  # tail: gap >= kmax
    observed = np.bincount(np.minimum(gaps, kmax), minlength=kmax + 1)[1:].astype(float)
    assert _chi2_against(observed, probs) > 1e-4
    # the mean gap of a geometric law, within 5 standard errors
    assert abs(gaps.mean() - 1 / p) < 5 * math.sqrt((1 - p) / p**2 / gaps.size)


def test_neurons_joints_runs_and_steps_are_independent():
    """Correlations of the count trains: between neurons of a population, between joints, between
    runs (seeds), and of a train with itself one step later, all within 5 standard errors."""
    lam = RATES["state"]
    c = _counts(lam, seeds=(0, 1), n_joints=2, cycles=4)
    trains = np.moveaxis(c, 2, 3).reshape(2, 2, 20, -1).astype(float)  # (run, joint, neuron, t)
    n_t = trains.shape[-1]
    bound = 5 / math.sqrt(n_t)

    def corr(a, b):
        return float(np.corrcoef(a, b)[0, 1])

    pairs = [(trains[0, 0, i], trains[0, 0, i + 1]) for i in range(19)]  # neighbouring neurons
    pairs += [(trains[0, 0, i], trains[0, 1, i]) for i in range(20)]  # same neuron, other joint
    pairs += [(trains[0, 0, i], trains[1, 0, i]) for i in range(20)]  # same neuron, other run
    pairs += [(trains[0, 0, i][:-1], trains[0, 0, i][1:]) for i in range(20)]  # lag one step
    worst = max(abs(corr(a, b)) for a, b in pairs)
    # with 79 pairs a 5-sigma bound is exceeded by chance with probability ~5e-5
    assert worst < bound, worst
    # the population's total count per step is Poisson(N lam) too (a sum of independent ones)
    tot = trains[0, 0].sum(axis=0)
    assert abs(tot.var() / tot.mean() - 1.0) < 5 * math.sqrt(2.0 / n_t)

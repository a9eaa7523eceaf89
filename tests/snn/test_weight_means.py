"""The compiled pathway means (dreach/snn/weight_means.py) against numpy's, bit for bit: the step
rows' pathway columns keep their bytes."""

from __future__ import annotations

import numpy as np
import pytest

from dreach.snn.batch import RunNetworks
from dreach.snn.coding import pathway_means
from dreach.snn.network import JointNetworks
from dreach.snn.weight_means import pathway_means_of
from dreach.spec import NetworkSpec
from dreach.sums import pairwise_sum


def _numpy_pathways(w, n_s, n_a):
    """coding.pathway_means of the pre-major copy (what the rows held before)."""
    pre_major = np.ascontiguousarray(w.transpose(0, 2, 1))[None]
    return pathway_means(pre_major)[0]


@pytest.mark.parametrize("n_s, n_a", [(20, 20), (1, 1), (3, 7), (8, 9), (13, 150), (70, 33)])
def test_compiled_means_equal_numpy_bit_for_bit(n_s, n_a):
    """Random weights, widely spread (log-normal) so that any other summation order shows: the
    pathway means equal numpy's exactly, for population sizes below, at and above numpy's
    blocks."""
    rng = np.random.default_rng(n_s * 1000 + n_a)
    for spread in (0.0, 8.0):
        g = 5
        w = rng.uniform(10.0, 1000.0, (g, 2 * n_a, 2 * n_s)) if spread == 0.0 \
            else np.exp(rng.normal(0.0, spread, (g, 2 * n_a, 2 * n_s)))
        some = np.array([4, 0, 2])
        out = np.empty((some.size, 4))
        pathway_means_of(w, some, n_s, n_a, out)
        np.testing.assert_array_equal(out, _numpy_pathways(w, n_s, n_a)[some])


def test_another_order_would_show():
    """The check above can fail: a plain left-to-right sum of such weights differs from numpy's
    pairwise one, and pairwise_sum is numpy's."""
    rng = np.random.default_rng(5)
    x = np.exp(rng.normal(0.0, 8.0, 800))
    plain = 0.0
    for v in x:
        plain += v
    assert plain != x.sum()
    assert pairwise_sum(x, 0, x.size) == x.sum()


@pytest.mark.parametrize("preset", ["graded_precise", "paper"])
def test_the_engines_means_read_in_place_equal_those_of_its_weights(preset):
    """After learning cycles: JointNetworks and RunNetworks give numpy's means of weights() (the
    copy the rows were computed from before), zeros for the runs not asked for."""
    b, j = 4, 3
    nets = RunNetworks(NetworkSpec(preset=preset), b, j, [3, 4, 5, 6])
    rng = np.random.default_rng(2)
    for _ in range(4):
        tgt = rng.uniform(-90.0, 90.0, (b, j))
        nets.step(tgt + rng.uniform(-30.0, 30.0, (b, j)), tgt, rng.uniform(0, 1, (b, j)),
                  rng.uniform(0, 1, (b, j)), np.ones(b, dtype=bool))
    eng = nets.shared if nets.shared is not None else None
    w = nets.weights()
    assert not np.all(w == w.flat[0])  # the weights learned apart
    want = pathway_means(w)
    active = np.array([True, False, True, True])
    got = nets.pathway_means(active)
    np.testing.assert_array_equal(got[active], want[active])
    assert not got[~active].any()
    np.testing.assert_array_equal(nets.pathway_means(), want)
    n_a = nets.net.populations.action
    post_major = np.ascontiguousarray(w.transpose(0, 1, 3, 2))  # the engine's layout
    up, down = nets.weight_means()
    np.testing.assert_array_equal(up, post_major[:, :, :n_a].mean(axis=(2, 3)))
    np.testing.assert_array_equal(down, post_major[:, :, n_a:].mean(axis=(2, 3)))
    if eng is not None:
        assert isinstance(eng, JointNetworks)
        np.testing.assert_array_equal(eng.pathway_means(), want)

"""Counter-based random numbers: splitmix64 of a Weyl sequence, and Poisson counts by inversion.

``z = mix64(key + counter * GAMMA)`` with a key per (seed, joint, index, stream); the sources use
the global grid step // 2 as counter (one hash serves two steps: high half even, low half odd).
Nothing depends on threads, blocks, lanes or scheduling.
"""

from __future__ import annotations

import math

import numpy as np

from ...jit import kernel

GAMMA = np.uint64(0x9E3779B97F4A7C15)
_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_S30 = np.uint64(30)
_S27 = np.uint64(27)
_S31 = np.uint64(31)
_S11 = np.uint64(11)
_INV53 = 1.0 / 9007199254740992.0
S32 = np.uint64(32)
S0 = np.uint64(0)
LO32 = np.uint64(0xFFFFFFFF)
_INV32 = 1.0 / 4294967296.0


@kernel(inline="always")
def mix64(z):
    """splitmix64 finaliser: a bijective 64-bit hash."""
    z = np.uint64(z)
    z = (z ^ (z >> _S30)) * _M1
    z = (z ^ (z >> _S27)) * _M2
    return z ^ (z >> _S31)


@kernel
def stream_key(seed, joint, index, stream):
    """Key of one random stream: (seed, joint, index, stream) hashed into 64 bits."""
    k = mix64(np.uint64(seed) * GAMMA + np.uint64(stream))
    k = mix64(k ^ (np.uint64(joint) * _M1))
    return mix64(k ^ (np.uint64(index) * _M2 + GAMMA))


@kernel
def uniform(key, counter):
    """The counter-th uniform in [0, 1) of the stream ``key`` (53-bit resolution)."""
    z = mix64(np.uint64(key) + np.uint64(counter) * GAMMA)
    return float(z >> _S11) * _INV53


@kernel(inline="always")
def half_uniform(z, odd):
    """The low (odd step) or high (even step) 32 bits of the hash z as a uniform in [0, 1)."""
    # (a signed conversion: the half is < 2^32, and uint64 -> float is slow on x86)
    return float(np.int64(z & LO32 if odd else z >> S32)) * _INV32


@kernel
def poisson_from_u(u, key_big, counter, lam, p0):
    """Poisson(lam) count from the uniform u (``p0 = exp(-lam)``); inversion, normal if lam > 30."""
    if lam <= 0.0 or u <= p0:
        return 0
    if lam <= 30.0:
        k = 0
        p = p0
        s = p0
        while u > s and k < 400:
            k += 1
            p *= lam / k
            s += p
        return k
    # large lam (extreme inputs only): Box-Muller normal approximation, never negative
    u2 = uniform(key_big, counter)
    z = math.sqrt(-2.0 * math.log(1.0 - u)) * math.cos(2.0 * math.pi * u2)
    x = math.floor(lam + math.sqrt(lam) * z + 0.5)
    return int(x) if x > 0.0 else 0


@kernel
def poisson_count(key, key_big, counter, lam, p0):
    """Poisson(lam) count of grid step ``counter`` of the per-neuron stream ``key``: one hash
    serves two steps (its high 32 bits the even step, its low 32 bits the odd one)."""
    if lam <= 0.0:
        return 0
    z = mix64(np.uint64(key) + np.uint64(counter >> 1) * GAMMA)
    u = half_uniform(z, (counter & 1) != 0)
    return poisson_from_u(u, key_big, counter, lam, p0)


@kernel
def uniform_block(seeds, n_joints, n_index, stream, counter, out):
    """``out[b, j, i] = uniform(stream_key(seeds[b], j, i, stream), counter)``."""
    for b in range(seeds.shape[0]):
        for j in range(n_joints):
            for i in range(n_index):
                out[b, j, i] = uniform(stream_key(seeds[b], j, i, stream), counter)


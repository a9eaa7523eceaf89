"""The engine's memory: networks in blocks of lanes, rows on whole cache lines, and the bytes a
spec implies, checked before anything is allocated."""

from __future__ import annotations

import numpy as np

from ..exceptions import SpecError
from ..spec import NetworkSpec
from . import kernels as K


def lane_layout(n_networks: int, n_iaf: int) -> tuple[int, int]:
    """(blocks, lanes): the fewest blocks of at most ``MAX_LANES`` lanes, lanes as even as can be
    (``n_iaf`` is not needed: the rows are padded instead, :func:`row_length`)."""
    blocks = -(-n_networks // K.MAX_LANES)
    return blocks, -(-n_networks // blocks)


def row_length(n_iaf: int, lanes: int) -> int:
    """Entries of one row of a block's state (``n_iaf`` neurons x ``lanes``), rounded up to whole
    64-byte lines so that every row starts on a line: padding columns, not padding lanes (a
    padding lane costs a network's work at every step; a padding column nothing)."""
    return -(-n_iaf * lanes // 8) * 8


def aligned_zeros(shape: tuple, dtype=np.float64, align: int = 64) -> np.ndarray:
    """np.zeros(shape, dtype) whose first byte is on an ``align``-byte boundary, so that SIMD loads
    and stores do not straddle cache lines (timed alone, the neuron update runs ~1.6x faster on
    aligned rows; inside the whole kernel the gain is within the noise, docs/engine.md)."""
    n = int(np.prod(shape)) * np.dtype(dtype).itemsize
    buf = np.zeros(n + align, dtype=np.uint8)
    start = (-buf.ctypes.data) % align
    return buf[start:start + n].view(dtype).reshape(shape)


MAX_NETWORK_BYTES = 4 << 30  # a sixth of the 24 GiB a 2-core machine of this project has


def network_bytes(net: NetworkSpec, n_batch: int, n_joints: int) -> int:
    """Bytes the numba engine holds for ``n_batch`` runs of ``n_joints`` joints at its peak while
    building. The per-synapse float64 arrays dominate: weights and eligibility traces of every
    network and padding lane, the initial weights drawn, and two transient copies; measured with
    tracemalloc: within 11 % for 6 to 30 networks; for one network an upper bound (its peak is 3
    to 5 of its synapse arrays)."""
    pops = net.populations
    n_pre, n_post = 2 * pops.sensory, 2 * pops.action
    n_iaf = n_pre + n_post + 2 * pops.reward
    G = int(n_batch) * int(n_joints)
    blocks, lanes = lane_layout(G, n_iaf)
    gp = blocks * lanes
    d = int(round(net.synapse.delay_ms / net.resolution_ms))
    per_net = (G + 2 * gp + 2) * n_pre * n_post + gp * (d + 1) * n_post + gp * n_pre
    rows = blocks * (4 + 2 * d + 2) * row_length(n_iaf, lanes)
    return 8 * (per_net + rows)


def check_network_memory(net: NetworkSpec, n_batch: int, n_joints: int) -> None:
    """SpecError, with the figure, when the networks of ``n_batch`` runs x ``n_joints`` joints
    would need more than :data:`MAX_NETWORK_BYTES` (checked before anything is allocated)."""
    need = network_bytes(net, n_batch, n_joints)
    if need > MAX_NETWORK_BYTES:
        pops = net.populations
        raise SpecError(f"network.populations: sensory {pops.sensory}, action {pops.action} for "
                        f"{n_batch} run{'s' if n_batch != 1 else ''} x {n_joints} joint"
                        f"{'s' if n_joints != 1 else ''} need {need / 2**30:.2f} GiB (2 x sensory x "
                        f"2 x action synapses per joint, 8 bytes each, several arrays); allowed: at "
                        f"most {MAX_NETWORK_BYTES / 2**30:.0f} GiB: fewer neurons, joints or runs")



"""Phase 2 of a step (:mod:`.cycle`): the list of the flat indices k = i L + lane that spiked.

About one neuron per network and step spikes, at places no branch predictor can guess, so nothing
here branches on a spike flag: the nonzero words of flags are listed first, then each word's
eight 0/1 bytes become an 8-bit mask by one multiply, whose set positions come from a table.
"""

from __future__ import annotations

import numpy as np

from ...jit import kernel


def _byte_mask_tables() -> tuple[np.ndarray, np.ndarray]:
    """For every 8-bit mask m: the positions of its set bits, ascending (padded with 0), and
    their count."""
    pos = np.zeros((256, 8), dtype=np.int64)
    cnt = np.zeros(256, dtype=np.int64)
    for m in range(256):
        bits = [b for b in range(8) if m >> b & 1]
        pos[m, : len(bits)] = bits
        cnt[m] = len(bits)
    return pos, cnt


_BIT_POS, _BIT_CNT = _byte_mask_tables()
# multiplying a word of eight 0/1 bytes by this moves byte i to bit 56 + i (no two partial
# products meet, so nothing carries): ``(x * _GATHER) >> 56`` is the 8-bit mask of the bytes
_GATHER = np.uint64(0x0102040810204080)
_S56 = np.uint64(56)


@kernel(noalias=True)
def collect_spikes(spk_w, w_lo, w_hi, nz, fired):
    """Phase 2: the flat indices k that spiked, ascending (``spk_w``: the spike flags viewed as
    uint64 words; only words [w_lo, w_hi) can hold a spike: the flags of the neuron types not
    updated stay False). About one neuron per network and step spikes, at places no branch
    predictor can guess, so nothing here branches on a flag: the nonzero words are listed first
    (``nz``), then each one's 0/1 bytes become an 8-bit mask whose set positions come from a
    table, eight entries written at once and the count advanced by the mask's popcount."""
    n_nz = 0
    for wd in range(w_lo, w_hi):
        nz[n_nz] = wd
        n_nz += spk_w[wd] != 0
    n = 0
    for a in range(n_nz):
        wd = nz[a]
        m = (spk_w[wd] * _GATHER) >> _S56
        base = wd * 8
        for b in range(8):
            fired[n + b] = base + _BIT_POS[m, b]
        n += _BIT_CNT[m]
    return n


@kernel
def spike_scratch(n_k, type_on, type_lo, type_hi, L):
    """Once per cycle: the spike flags (and their uint64 view), the list buffers, and the words
    [w_lo, w_hi) that can hold a spike (those of the neuron types updated in this cycle)."""
    n_words = (n_k + 7) // 8
    spk = np.zeros(8 * n_words, dtype=np.bool_)  # padding flags stay False
    spk_w = spk.view(np.uint64)
    k_lo = n_k
    k_hi = 0
    for t in range(type_on.shape[0]):
        if type_on[t]:
            k_lo = min(k_lo, type_lo[t] * L)
            k_hi = max(k_hi, type_hi[t] * L)
    w_lo = k_lo // 8
    w_hi = (k_hi + 7) // 8 if k_hi > k_lo else w_lo
    fired = np.empty(8 * n_words + 8, dtype=np.int64)  # (+8: a word's eight entries at once)
    nz = np.empty(n_words + 1, dtype=np.int64)  # the nonzero spike words of a step
    return spk, spk_w, fired, nz, w_lo, w_hi

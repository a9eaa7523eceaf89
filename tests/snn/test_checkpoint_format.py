"""Checkpoint format, on this machine: a version-2 layout continues bit for bit, and any other
version is refused in one line before anything is written (WeightsError). The committed v2 file
written on another CPU is tested in test_checkpoint.py, within stated ulps."""

from __future__ import annotations

import numpy as np
import pytest

from dreach.exceptions import WeightsError
from dreach.snn.network import JointNetworks

from .checkpoint_inputs import NET, as_v2, drive, driven_state


def test_version_2_layout_loads_and_continues_bit_exactly(tmp_path):
    """A v2 file written on this machine (today's state in the v2 layout) restored, then 3 more
    cycles == 7 uninterrupted cycles: every output and every state array bit for bit."""
    ref = JointNetworks(NET, 2, 2, [3, 4])
    drive(ref, range(4))
    path = tmp_path / "v2.npz"
    np.savez_compressed(path, **as_v2(ref.state_dict()))
    with np.load(path) as z:
        d = {k: z[k] for k in z.files}
    back = JointNetworks(NET, 2, 2, [0, 0])
    back.load_state_dict(d)
    for a, b in zip(drive(ref, range(4, 7)), drive(back, range(4, 7)), strict=True):
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x, y)
    sa, sb = ref.state_dict(), back.state_dict()
    assert sa.keys() == sb.keys()
    for key in sa:
        np.testing.assert_array_equal(sa[key], sb[key], err_msg=key)


@pytest.mark.parametrize("version,match", [(1, "format version 1 is not one this engine reads"),
                                           (4, "format version 4 is not one"),
                                           ("three", "is not an integer"),
                                           (None, "no format version")])
def test_other_versions_are_one_line_weights_errors(tmp_path, version, match):
    d = as_v2(driven_state())
    if version is None:
        del d["version"]
    else:
        d["version"] = np.array(version)
    path = tmp_path / "ck.npz"
    np.savez(path, **d)
    eng = JointNetworks(NET, 2, 2, [3, 4])
    before = eng.state_dict()
    with pytest.raises(WeightsError, match=match) as exc:
        JointNetworks.load(path, NET)
    assert "\n" not in str(exc.value)
    with pytest.raises(WeightsError, match=match):
        eng.load_state_dict(d)
    after = eng.state_dict()
    for key in before:  # refused before anything was written
        np.testing.assert_array_equal(before[key], after[key], err_msg=key)

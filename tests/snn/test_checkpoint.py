"""Checkpoint versions against the committed v2 file (written on another CPU: compared within
tests/committed.py's ulps), version 3 written without ``hl``, and a bad version through the CLI
(exit 2). The same-machine, bit-exact format tests are in test_checkpoint_format.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from committed import assert_same_within_ulps

from dreach.loop.build import save_weights
from dreach.snn.checkpoint import CHECKPOINT_VERSION, spec_fingerprint
from dreach.snn.network import JointNetworks

from .checkpoint_inputs import NET, drive

# Written by the engine at commit a91c5d9 (checkpoint version 2) by
#   e = JointNetworks(NET, 2, 2, [3, 4]); drive(e, 4); np.savez_compressed(path, **e.state_dict())
V2_FILE = Path(__file__).parent / "data" / "checkpoint_v2.npz"

def _v2() -> dict:
    with np.load(V2_FILE) as z:
        d = {k: z[k] for k in z.files}
    # the spec fingerprint is today's (fields added to NetworkSpec since then change it; the
    # format is what is tested here)
    d["spec"] = np.array(spec_fingerprint(NET))
    return d


def test_version_3_is_written_without_hl(tmp_path):
    eng = JointNetworks(NET, 2, 2, [3, 4])
    assert CHECKPOINT_VERSION == 3
    assert not hasattr(eng.state, "hl")
    save_weights(eng, tmp_path / "ck.npz")
    with np.load(tmp_path / "ck.npz") as z:
        assert int(z["version"]) == 3 and "hl" not in z.files


def test_version_2_file_holds_what_todays_engine_computes():
    """The committed v2 file (written on another CPU) against today's engine after the same 4
    cycles: integer and boolean state exactly, floats within tests/committed.py's ULPS (another
    CPU's exp may round differently in the last bit; bit-identity is a same-machine promise)."""
    d = _v2()
    assert int(d["version"]) == 2 and d["hl"].shape == d["w"].shape and not d["hl"].any()
    ref = JointNetworks(NET, 2, 2, [3, 4])
    drive(ref, range(4))
    ref_state = ref.state_dict()
    for key in ref_state:
        if key not in ("version", "spec"):
            assert_same_within_ulps(d[key], ref_state[key], err_msg=key)


def test_version_2_file_loads_and_continues():
    """The committed v2 file restored, then 3 more cycles: the same spikes as 7 uninterrupted
    cycles of today's engine, and every float within 1e-9 relative (the file's last-bit
    differences on another CPU may grow through 3 cycles of exp and products, never to this)."""
    d = _v2()
    ref = JointNetworks(NET, 2, 2, [3, 4])
    drive(ref, range(4))
    back = JointNetworks(NET, 2, 2, [0, 0])
    back.load_state_dict(d)
    for a, b in zip(drive(ref, range(4, 7)), drive(back, range(4, 7)), strict=True):
        for x, y in zip(a, b, strict=True):
            if np.issubdtype(np.asarray(x).dtype, np.floating):
                np.testing.assert_allclose(y, x, rtol=1e-9, atol=1e-12)
            else:  # spike counts, signs: exact
                assert_same_within_ulps(y, x)
    assert ref.weights().std() > 0.0 and not np.array_equal(ref.weights(), _weights_at_start())


def _weights_at_start() -> np.ndarray:
    return JointNetworks(NET, 2, 2, [3, 4]).weights()


def test_unknown_version_through_the_cli_is_exit_2(tmp_path, cli):
    """`dreach evaluate --weights` of a checkpoint of version 99: one line on stderr, exit 2."""
    from tiny import tiny_spec, write_spec

    spec = write_spec(tmp_path / "s.yaml", tiny_spec([5], schedule=[{"reward": "towards",
                                                                      "steps": 3}]))
    code, _, err = cli("train", str(spec), "--out", str(tmp_path / "t"), "--no-progress")
    assert code == 0, err
    z = dict(np.load(tmp_path / "t/weights.npz"))
    assert int(z["version"]) == 3
    z["version"] = np.array(99)
    np.savez(tmp_path / "v99.npz", **z)
    code, _, err = cli("evaluate", str(spec), "--out", str(tmp_path / "e"), "--no-progress",
                       "--weights", str(tmp_path / "v99.npz"))
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, (code, err)
    assert "v99.npz" in lines[0] and "format version 99" in lines[0], lines[0]

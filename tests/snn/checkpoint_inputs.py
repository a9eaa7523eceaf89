"""The inputs the checkpoint tests drive an engine with (one definition for both files)."""

from __future__ import annotations

import numpy as np

from dreach.snn.network import JointNetworks
from dreach.spec import NetworkSpec

NET = NetworkSpec.model_validate({"preset": "dreach",
                                  "populations": {"sensory": 6, "action": 6, "reward": 3}})


def drive(eng: JointNetworks, cycles: range) -> list:
    """The generator's inputs: cycle c draws from default_rng(c); run 1 freezes from cycle 2."""
    out = []
    for c in cycles:
        rs = np.random.default_rng(c)
        out.append(eng.step(rs.uniform(-90, 90, (2, 2)), rs.uniform(-90, 90, (2, 2)),
                            rs.random((2, 2)), rs.random((2, 2)), np.array([True, c < 2])))
    return out


def as_v2(state: dict) -> dict:
    """Today's state dict in the version-2 layout: an all-zero ``hl`` beside ``w``."""
    d = dict(state)
    d["version"] = np.array(2)
    d["hl"] = np.zeros_like(d["w"])
    return d



def driven_state() -> dict:
    """Today's engine state after the generator's 4 cycles (what the committed v2 file holds)."""
    eng = JointNetworks(NET, 2, 2, [3, 4])
    drive(eng, range(4))
    return eng.state_dict()

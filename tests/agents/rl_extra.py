"""Whether the `rl` extra is installed, the mark that skips an agent test without it, and the
comparison of an env's target rows with the loop's (one definition for every agent test file)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

try:
    import sb3_contrib  # noqa: F401
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401

    HAVE_SB3 = True
except ImportError:
    HAVE_SB3 = False
needs_sb3 = pytest.mark.skipif(not HAVE_SB3, reason="the rl extra is not installed (stable-baselines3, "
                                "sb3-contrib and torch: pip install 'dreach[rl]')")


def assert_same_target_rows(rows: list[dict], want: pd.DataFrame) -> None:
    """An agent driven through the env gives the loop's target rows: the same targets reached,
    the mean distance within 1e-4 deg and the EE error within 1e-2 mm (predict() unscales its
    float32 action, a no-op on [-1, 1] up to rounding: ~1e-6 deg a step)."""
    got = pd.DataFrame(rows)
    assert got["target_id"].tolist() == want["target_id"].tolist()
    assert got["reached"].tolist() == want["reached"].tolist()
    np.testing.assert_allclose(got["mean_dist_deg"], want["mean_dist_deg"], atol=1e-4)
    np.testing.assert_allclose(got["ee_pos_err_mm"], want["ee_pos_err_mm"], atol=1e-2)

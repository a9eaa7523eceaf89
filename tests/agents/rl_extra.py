"""Whether the `rl` extra is installed, and the mark that skips an agent test without it (one
definition for every agent test file)."""

from __future__ import annotations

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

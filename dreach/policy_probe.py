"""``python -m dreach.policy_probe SPEC``: the policy probe's earlier command path, kept working;
the probe itself is :mod:`dreach.bench.probe` (``python -m dreach.bench.probe``)."""

from __future__ import annotations

import sys

from .bench.probe import main

if __name__ == "__main__":
    sys.exit(main())

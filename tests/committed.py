"""Comparing today's numbers with numbers committed to the repository, on any x86-64 CPU.

Bit-identity is promised between two runs on one machine and build (tests elsewhere compare
bytes for that). A committed file was written on one CPU; another CPU's libm or vector path may
round an ``exp`` or a ``sin`` differently in the last bit, so a committed float is compared
within a stated number of units in the last place (ulps), integers and strings exactly.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pandas as pd

# A handful of roundings in one value's history (an exp, a sum, a product) stay within this.
ULPS = 4


def ulp_distance(a, b) -> np.ndarray:
    """How many representable float64 values lie between a and b, elementwise (0 where equal)."""
    a = np.ascontiguousarray(a, dtype=np.float64).ravel()
    b = np.ascontiguousarray(b, dtype=np.float64).ravel()

    def key(x: np.ndarray) -> list[int]:
        # sign-magnitude bit patterns onto one monotone integer line (-0.0 and 0.0 both 0)
        return [int(i) if i >= 0 else -(int(i) & 0x7FFFFFFFFFFFFFFF) for i in x.view(np.int64)]

    return np.array([abs(x - y) for x, y in zip(key(a), key(b), strict=True)], dtype=float)


def assert_same_within_ulps(actual, expected, ulps: int = ULPS, err_msg: str = "") -> None:
    """Floats within ``ulps`` units in the last place (NaN equal to NaN); anything else exact."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    assert actual.shape == expected.shape, (err_msg, actual.shape, expected.shape)
    if not (np.issubdtype(actual.dtype, np.floating) or np.issubdtype(expected.dtype, np.floating)):
        np.testing.assert_array_equal(actual, expected, err_msg=err_msg)
        return
    a, b = actual.astype(np.float64), expected.astype(np.float64)
    nan_a, nan_b = np.isnan(a), np.isnan(b)
    np.testing.assert_array_equal(nan_a, nan_b, err_msg=f"{err_msg}: NaN positions")
    ok = ~nan_a
    dist = ulp_distance(a[ok], b[ok])
    worst = float(dist.max()) if dist.size else 0.0
    assert worst <= ulps, f"{err_msg}: {worst:.0f} ulps apart (allowed {ulps})"


def assert_csv_matches_committed(new: Path, committed: Path, abs_tol: dict[str, float],
                                 below: dict[str, float] | None = None) -> None:
    """A generated CSV against the committed one: the same columns and rows, every column not
    named in ``abs_tol`` or ``below`` equal as text; a column in ``abs_tol`` within that absolute
    tolerance (its printed precision and what another CPU's rounding can move it); a column in
    ``below`` (residuals a solver stops on) at most that bound in both files."""
    below = below or {}
    got = pd.read_csv(io.BytesIO(new.read_bytes()), dtype=str)
    want = pd.read_csv(io.BytesIO(committed.read_bytes()), dtype=str)
    assert list(got.columns) == list(want.columns), (new.name, list(got.columns))
    assert len(got) == len(want), (new.name, len(got), len(want))
    for col in want.columns:
        if col in abs_tol:
            diff = np.abs(got[col].astype(float).to_numpy() - want[col].astype(float).to_numpy())
            assert diff.max() <= abs_tol[col], f"{new.name}: {col} differs by {diff.max():.3g}"
        elif col in below:
            for frame in (got, want):
                assert frame[col].astype(float).max() <= below[col], f"{new.name}: {col}"
        else:
            assert got[col].tolist() == want[col].tolist(), f"{new.name}: column {col}"


def assert_sidecar_matches_committed(new: Path, committed: Path) -> None:
    """A dataset's JSON sidecar against the committed one: every field equal except the package
    versions it records and the FK check's measured maxima, which must stay within its
    stated tolerances (they are residuals: another CPU moves them in their last digits)."""
    side_new, side_old = json.loads(new.read_text()), json.loads(committed.read_text())
    for side in (side_new, side_old):
        side.pop("versions", None)
        check = side.get("fk_check", {})
        assert check.get("max_pos_err_m", 0.0) <= check.get("tol_pos_m", np.inf), new.name
        assert check.get("max_rot_err_rad", 0.0) <= check.get("tol_rot_rad", np.inf), new.name
        check.pop("max_pos_err_m", None)
        check.pop("max_rot_err_rad", None)
    assert side_new == side_old, new.name


# The committed datasets' columns: poses and angles are printed with 9 decimals (2 units of the
# last digit allowed); a joint angle is where IK stopped, within its 1e-5 m / 1e-5 rad tolerance,
# so another CPU's iterate may land up to 1e-3 deg away; the IK residuals need only stay under
# the dataset spec's tolerances.
DATASET_POSE_TOL = {c: 2e-9 for c in ("x_m", "y_m", "z_m", "quat_x", "quat_y", "quat_z", "quat_w")}
DATASET_IK_BELOW = {"ik_pos_err_m": 1e-5, "ik_rot_err_rad": 1e-5}


def assert_dataset_matches_committed(new_csv: Path, committed_csv: Path, n_joints: int) -> None:
    """A regenerated dataset (CSV and sidecar) against the committed one, on any x86-64 CPU."""
    tol = dict(DATASET_POSE_TOL)
    tol.update({f"q{i + 1}_deg": 1e-3 for i in range(n_joints)})
    assert_csv_matches_committed(new_csv, committed_csv, tol, DATASET_IK_BELOW)
    assert_sidecar_matches_committed(new_csv.with_suffix(".json"), committed_csv.with_suffix(".json"))

"""The paper's four claims about Fig. 8, checked on a sweep's ``fig8.csv`` (SNN rows).

``python -m dreach.sweep.claims RESULTS_DIR`` prints one line per claim: the numbers it rests on
and whether it holds here; with ``--tables`` first the grid as three Markdown tables (reached,
distance ± σ, steps to reach ± SD, the IK baseline beside them), as the README shows them.
The criteria (the paper states none):

* distance grows with DoF: the mean distance per DoF (averaged over the learned-target counts k)
  has a Spearman rank correlation with DoF of at least 0.8;
* distance and σ stay about flat over k: for every DoF, the least-squares line over k changes by
  at most 15 % of that DoF's mean between the smallest and the largest k (a trend, not the
  cell-to-cell noise);
* the SD of the time to reach grows with DoF: as the first claim, on ``steps_sd``;
* the mean time to reach is smallest around 3-5 learned targets: for a DoF, the smallest mean is
  at k in 3..5 and lies more than two standard errors (``steps_sd`` / sqrt(targets reached))
  below the means at the smallest and the largest k.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd

FLAT_TREND = 0.15
RANK_CORR_MIN = 0.8
MIN_AT = (3, 4, 5)


def _spearman(x: np.ndarray, y: np.ndarray) -> float:
    rx, ry = pd.Series(x).rank().to_numpy(), pd.Series(y).rank().to_numpy()
    if rx.std() == 0 or ry.std() == 0:
        return float("nan")
    return float(np.corrcoef(rx, ry)[0, 1])


def check(fig8: pd.DataFrame) -> list[tuple[str, bool | None, str]]:
    """(claim, holds, the numbers) for each claim, from the rows of ``fig8.csv``; ``holds`` is None
    where the grid cannot test it (fewer than 3 DoF or 3 learned-target counts, nothing
    reached)."""
    snn = fig8[fig8["controller"] == "snn"].sort_values(["dof", "train_targets"])
    by_dof = snn.groupby("dof")
    dofs = np.array(sorted(snn["dof"].unique()))
    n_k = snn["train_targets"].nunique()
    out: list[tuple[str, bool | None, str]] = []

    def grows(col: str, claim: str, what: str, unit: str, digits: int) -> None:
        per = by_dof[col].mean()
        if len(dofs) < 3 or per.isna().any():
            out.append((claim, None, f"needs 3 or more DoF with values (got {len(dofs)})"))
            return
        y = per.loc[dofs].to_numpy()
        rho = _spearman(dofs, y)
        slope = float(np.polyfit(dofs, y, 1)[0])
        out.append((claim, bool(rho >= RANK_CORR_MIN),
                    f"{what} per DoF {', '.join(f'{d}: {v:.{digits}f}{unit}' for d, v in per.items())}; "
                    f"Spearman {rho:.2f}, slope {slope:+.3f}{unit} per DoF"))

    grows("mean_dist_deg", "distance grows with DoF", "mean distance", "°", 2)

    claim = "distance and σ about flat over the learned targets"
    if n_k < 3 or snn.empty:
        out.append((claim, None, f"needs 3 or more learned-target counts (got {n_k})"))
    else:
        trends = []
        for col, label in (("mean_dist_deg", "distance"), ("sigma_deg", "σ")):
            rel = {}
            for d, cells in by_dof:
                cells = cells.dropna(subset=[col])
                k, y = cells["train_targets"].to_numpy(float), cells[col].to_numpy(float)
                mean = y.mean() if len(y) else 0.0
                rel[d] = 0.0 if mean <= 0 or len(k) < 2 else \
                    float(np.polyfit(k, y, 1)[0] * (k.max() - k.min()) / mean)
            trends.append((label, rel))
        worst = max(abs(v) for _, rel in trends for v in rel.values())
        out.append((claim, bool(worst <= FLAT_TREND),
                    "; ".join(f"{label}: linear trend over the k range per DoF "
                              f"{', '.join(f'{d}: {100 * v:+.0f} %' for d, v in rel.items())}"
                              for label, rel in trends)))

    grows("steps_sd", "SD of the time to reach grows with DoF", "mean SD", " steps", 1)

    claim = "mean time to reach smallest around 3-5 learned targets"
    parts, hold = [], []
    for d, cells in by_dof:
        cells = cells.set_index("train_targets")
        steps = cells["steps_to_reach"].dropna()
        if len(steps) < 3:
            parts.append(f"{d} DoF: untestable ({len(steps)} learned-target counts with a target reached)")
            continue
        n_reached = (cells["targets"] * cells["reached_pct"] / 100.0).clip(lower=1.0)
        se = (cells["steps_sd"] / np.sqrt(n_reached)).reindex(steps.index)
        k_min = int(steps.idxmin())
        k_lo, k_hi = int(steps.index.min()), int(steps.index.max())
        # a dip: lower than both ends by more than 2 standard errors (an end with no SD: unknown)
        inside = k_lo < k_min < k_hi
        deep = inside and all(np.isfinite(se[k]) and np.isfinite(se[k_min])
                              and steps[k] - steps[k_min] > 2.0 * np.hypot(se[k], se[k_min])
                              for k in (k_lo, k_hi))
        hold.append(bool(k_min in MIN_AT and deep))
        how = "a dip" if deep else ("at an end of the range" if not inside else "within 2 SE of the ends")
        parts.append(f"{d} DoF: min {steps[k_min]:.1f} at k = {k_min} ({how}), "
                     f"range {steps.min():.1f}-{steps.max():.1f}")
    out.append((claim, (all(hold) if hold else None),
                f"holds at {sum(hold)} of {len(hold)} testable DoF; " + "; ".join(parts)))
    return out


def markdown_tables(fig8: pd.DataFrame, goal_pct: float = 95.0) -> str:
    """The grid of ``fig8.csv`` as three Markdown tables, DoF down and learned targets k across:
    reached (%, cells below ``goal_pct`` in bold; IK per DoF beside), mean distance ± σ (deg),
    mean steps to reach ± SD (IK beside); where the grid has them, the end-effector error's
    median / p90 (mm) and the shares ending within 5 cm / 1 cm / 5 mm."""
    snn = fig8[fig8["controller"] == "snn"].set_index(["dof", "train_targets"]).sort_index()
    ik = fig8[fig8["controller"] == "ik"].groupby("dof").first()
    dofs = sorted(snn.index.get_level_values(0).unique())
    ks = sorted(snn.index.get_level_values(1).unique())

    def table(title: str, cell, ik_cell=None) -> list[str]:
        head = ["DoF", *[f"k = {k}" if i == 0 else str(k) for i, k in enumerate(ks)]]
        head += ["IK"] if ik_cell else []
        lines = [title, "", "| " + " | ".join(head) + " |",
                 "|" + "|".join("---:" for _ in head) + "|"]
        for d in dofs:
            row = [str(d), *[cell(snn.loc[(d, k)]) if (d, k) in snn.index else "–" for k in ks]]
            row += [ik_cell(ik.loc[d]) if d in ik.index else "–"] if ik_cell else []
            lines.append("| " + " | ".join(row) + " |")
        return [*lines, ""]

    def pct(r) -> str:
        v = float(r["reached_pct"])
        text = f"{v:.0f}" if v == round(v) else f"{v:.1f}"
        return f"**{text}**" if v < goal_pct else text

    def pm(r, mean: str, spread: str, digits: int) -> str:
        if not np.isfinite(r[mean]):
            return "–"  # nothing reached: no steps to reach
        return f"{r[mean]:.{digits}f} ± {r[spread]:.{digits}f}"

    out = table("Reached (%):", pct, pct)
    out += table("Mean distance ± σ over the joints (deg, at each target's last step):",
                 lambda r: pm(r, "mean_dist_deg", "sigma_deg", 2))
    out += table("Steps to reach ± SD (150 ms each):",
                 lambda r: pm(r, "steps_to_reach", "steps_sd", 0),
                 lambda r: f"{r['steps_to_reach']:.0f}" if np.isfinite(r["steps_to_reach"]) else "–")
    if {"ee_pos_median_mm", "ee_pos_p90_mm"} <= set(snn.columns):
        out += table("End-effector position error at each target's last step, median / p90 (mm):",
                     lambda r: f"{r['ee_pos_median_mm']:.1f} / {r['ee_pos_p90_mm']:.1f}")
    if {"within_50mm_pct", "within_10mm_pct", "within_5mm_pct"} <= set(snn.columns):
        out += table("Targets ending within 5 cm / 1 cm / 5 mm of the target position (%):",
                     lambda r: "{:.0f} / {:.0f} / {:.0f}".format(
                         r["within_50mm_pct"], r["within_10mm_pct"], r["within_5mm_pct"]))
    return "\n".join(out)


USAGE = ("usage: python -m dreach.sweep.claims RESULTS_DIR [--tables]\n\n"
         "Check the paper's Fig. 8 claims against a sweep's output (RESULTS_DIR/fig8.csv):\n"
         "one line per claim (holds, does not hold, not testable) with its numbers.\n\n"
         "  --tables    print the Markdown tables of the cells first\n"
         "  -h, --help  show this help")


def main(argv: list[str]) -> int:
    if "-h" in argv or "--help" in argv:
        print(USAGE)
        return 0
    tables = "--tables" in argv
    argv = [a for a in argv if a != "--tables"]
    unknown = [a for a in argv if a.startswith("-")]
    if unknown:
        print(f"error: {unknown[0]}: unknown option; allowed: --tables, --help", file=sys.stderr)
        return 2
    if len(argv) != 1:
        print(USAGE.splitlines()[0], file=sys.stderr)
        return 2
    path = Path(argv[0]) / "fig8.csv"
    if not path.is_file():
        print(f"error: {path}: not found (run the sweep first)", file=sys.stderr)
        return 2
    if tables:
        print(markdown_tables(pd.read_csv(path)))
    for claim, holds, numbers in check(pd.read_csv(path)):
        verdict = {True: "holds", False: "does not hold", None: "not testable"}[holds]
        print(f"{verdict}: {claim}: {numbers}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

"""The paper's Fig. 8 claims, checked on made-up grids where each one holds or fails."""

from __future__ import annotations

import pandas as pd

from dreach.sweep.claims import check, main, markdown_tables


def _frame(dist, sigma, steps, sd, dofs=(1, 2, 3, 4), ks=(1, 3, 5, 10), reached=lambda d, k: 100.0):
    rows = [{"controller": c, "dof": d, "train_targets": k, "targets": 1000, "reached_pct": reached(d, k),
             "mean_dist_deg": dist(d, k), "sigma_deg": sigma(d, k), "steps_to_reach": steps(d, k),
             "steps_sd": sd(d, k)} for c in ("snn", "ik") for d in dofs for k in ks]
    df = pd.DataFrame(rows)
    df.loc[df["controller"] == "ik", ["mean_dist_deg", "steps_to_reach"]] = 0.0  # ignored
    return df


def _grid(*args, **kw):
    return {claim: holds for claim, holds, _ in check(_frame(*args, **kw))}


def test_the_paper_s_picture_holds_on_every_claim():
    got = _grid(dist=lambda d, k: 2.0 + 0.3 * d, sigma=lambda d, k: 1.0 + 0.1 * d,
                steps=lambda d, k: 150 + 10 * d + (0 if k in (3, 5) else 20),
                sd=lambda d, k: 20 + 5 * d)
    assert all(got.values()), got


def test_each_claim_fails_where_the_numbers_say_otherwise():
    got = _grid(dist=lambda d, k: 3.0 - 0.2 * d,  # shrinks with DoF
                sigma=lambda d, k: 1.0 + 0.1 * k,  # grows with k: not flat
                steps=lambda d, k: 150 + k,  # smallest at k = 1
                sd=lambda d, k: 30 - d)  # SD shrinks with DoF
    assert not any(got.values()), got


def test_a_minimum_within_the_noise_is_not_a_minimum():
    """A dip of 1 step at k = 3 when the standard error is ~1.6 steps (sd 50, 1000 targets)."""
    got = _grid(dist=lambda d, k: 2.0 + 0.3 * d, sigma=lambda d, k: 1.0,
                steps=lambda d, k: 160 - (1 if k == 3 else 0), sd=lambda d, k: 50.0)
    assert not got["mean time to reach smallest around 3-5 learned targets"]


def test_cli_needs_a_results_dir_with_fig8_csv(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    assert "fig8.csv: not found" in capsys.readouterr().err


def test_a_minimum_at_an_end_of_the_range_is_no_dip():
    """Times rising from the smallest k swept (3): the minimum is at k = 3 but it is no dip."""
    got = _grid(dist=lambda d, k: 2.0, sigma=lambda d, k: 1.0, steps=lambda d, k: 150 + 10 * k,
                sd=lambda d, k: 20.0, ks=(3, 5, 10))
    assert got["mean time to reach smallest around 3-5 learned targets"] is False


def test_grids_too_small_or_unreached_are_not_testable():
    one_k = _grid(dist=lambda d, k: 2.0 + d, sigma=lambda d, k: 1.0, steps=lambda d, k: 150.0,
                  sd=lambda d, k: 20.0 + d, ks=(3,))
    assert one_k["distance grows with DoF"] is True
    assert one_k["distance and σ about flat over the learned targets"] is None
    assert one_k["mean time to reach smallest around 3-5 learned targets"] is None
    one_dof = _grid(dist=lambda d, k: 2.0, sigma=lambda d, k: 1.0, steps=lambda d, k: 150.0,
                    sd=lambda d, k: 20.0, dofs=(6,))
    assert one_dof["distance grows with DoF"] is None
    assert one_dof["SD of the time to reach grows with DoF"] is None
    nan = float("nan")
    unreached = _grid(dist=lambda d, k: 2.0, sigma=lambda d, k: 1.0,
                      steps=lambda d, k: nan if d == 2 else 150 + abs(k - 4),
                      sd=lambda d, k: nan if d == 2 else 1.0,
                      reached=lambda d, k: 0.0 if d == 2 else 100.0)
    assert unreached["mean time to reach smallest around 3-5 learned targets"] is True  # 3 DoF left
    assert unreached["SD of the time to reach grows with DoF"] is None


def test_markdown_tables_of_the_grid(tmp_path, capsys):
    """Three tables, DoF down and k across; a cell below 95 % in bold; IK per DoF beside; the CLI
    prints them before the claims with --tables."""
    df = _frame(dist=lambda d, k: 2.0 + 0.25 * d, sigma=lambda d, k: 1.5, steps=lambda d, k: 150.0 + d,
                sd=lambda d, k: 28.4, dofs=(1, 2), ks=(1, 10),
                reached=lambda d, k: 90.0 if (d, k) == (2, 10) else 100.0)
    df.loc[df["controller"] == "ik", "steps_to_reach"] = 104.6
    text = markdown_tables(df)
    lines = text.splitlines()
    assert "| DoF | k = 1 | 10 | IK |" in lines
    assert "| 2 | 100 | **90** | 100 |" in lines
    assert "| 1 | 2.25 ± 1.50 | 2.25 ± 1.50 |" in lines
    assert "| 2 | 152 ± 28 | 152 ± 28 | 105 |" in lines
    nothing = df.index[(df["controller"] == "snn") & (df["dof"] == 1) & (df["train_targets"] == 1)]
    df.loc[nothing, ["reached_pct", "steps_to_reach", "steps_sd"]] = [0.0, float("nan"), float("nan")]
    assert "| 1 | – | 151 ± 28 | 105 |" in markdown_tables(df).splitlines()
    assert "End-effector" not in text  # a grid without the error columns: no error tables
    df = df.assign(ee_pos_median_mm=3.44, ee_pos_p90_mm=6.25, within_50mm_pct=100.0,
                   within_10mm_pct=96.0, within_5mm_pct=77.5)
    lines = markdown_tables(df).splitlines()
    assert "| 2 | 3.4 / 6.2 | 3.4 / 6.2 |" in lines  # (6.25 rounds to even)
    assert "| 1 | 100 / 96 / 78 | 100 / 96 / 78 |" in lines
    df.to_csv(tmp_path / "fig8.csv", index=False)
    assert main([str(tmp_path), "--tables"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("Reached (%):")
    assert out.index("Steps to reach") < out.index(": distance grows with DoF:")

"""``dreach.bench.summary``: the linear fit and the goals."""

from __future__ import annotations

import pytest

import dreach.bench as br


def test_linear_fit_recovers_slope():
    """The cost slope: exact line in, slope, intercept and R^2 = 1 out."""
    dofs = [1, 4, 16, 64]
    fit = br.fit_line(dofs, [0.002 + 3e-4 * d for d in dofs])
    assert fit["s_per_joint_cycle"] == pytest.approx(3e-4, rel=1e-9)
    assert fit["intercept_s"] == pytest.approx(0.002, rel=1e-9)
    assert fit["r2"] == pytest.approx(1.0, abs=1e-12)


def _row(dof, backend, threads, loop, sec, status="ok", preset="paper"):
    row = br.empty_row(dof, backend, threads, loop, preset)
    row.update(status=status, sec_per_cycle=sec, rtf=0.15 / sec, rtf_best=0.15 / sec)
    return row


def _goals(rows):
    """The goals by their text up to the first ' (' (the two 13-DoF goals by their whole text)."""
    return {g["goal"].split(" (")[0]: g for g in br.summarize(rows)["goals"]}


def test_goals_pass_fail_and_not_measured():
    """Goals from synthetic rows: each threshold on the right side, undecidable ones None."""
    rows = [_row(13, "numba", 1, "snn", 0.00091), _row(13, "nest", 1, "snn", 0.7),
            _row(13, "numba", 1, "snn", 0.00091, preset="dreach"),  # 1.0x at 13 DoF ...
            _row(64, "numba", 1, "snn", 0.004), _row(64, "numba", 1, "snn", 0.0048, preset="dreach"),
            _row(6, "numba", 1, "snn", 0.002), _row(6, "numba", 1, "full", 0.005),
            _row(1024, "numba", 1, "snn", 0.2), _row(1024, "numba", 2, "snn", 0.1),
            _row(2048, "numba", 2, "snn", 0.14)]
    goals = _goals(rows)
    per_jc = goals["paper preset, 13 DoF, 1 thread: ms per joint-cycle"]
    assert per_jc["measured"] == pytest.approx(0.07) and per_jc["passed"] is True
    rtf = goals["paper preset, 13 DoF, 1 thread: real-time factor"]
    assert rtf["measured"] == pytest.approx(0.15 / 0.00091) and rtf["passed"] is True
    dreach = goals["preset dreach against paper, same DoF"]
    assert dreach["measured"] == pytest.approx(1.2) and dreach["passed"] is False  # ... 1.2x at 64
    assert goals["numba / NEST at 13 DoF, 1 thread each"]["measured"] == pytest.approx(0.7 / 0.00091)
    assert goals["numba / NEST at 13 DoF, 1 thread each"]["passed"] is True
    assert goals["largest real-time DoF, 2 threads"]["measured"] == 2048  # rtf 1.07
    assert goals["largest real-time DoF, 2 threads"]["passed"] is True
    assert goals["2 threads against 1 at 1024 DoF"]["measured"] == pytest.approx(2.0)
    assert goals["2 threads against 1 at 1024 DoF"]["passed"] is True
    assert goals["full/snn seconds per cycle at 6 DoF"]["measured"] == pytest.approx(2.5)
    assert goals["full/snn seconds per cycle at 6 DoF"]["passed"] is False
    assert goals["cost linear in DoF: R^2 of the fit"]["passed"] is not None
    only_small = br.summarize([_row(6, "numba", 1, "snn", 0.002)])["goals"]
    assert [g["passed"] for g in only_small] == [None] * len(only_small) and len(only_small) == 13
    nest_full = _row(1, "nest", 1, "full", 0.06)
    nest_full.update(start_over_run=1.12, end_over_run=1.4)
    loop = _goals([nest_full])["NEST closed-loop cycle over nest.Run alone"]
    assert loop["measured"] == pytest.approx(1.4) and loop["passed"] is False


@pytest.mark.parametrize(("rows", "measured", "passed"), [
    ([(512, 0.1)], None, None),  # real time at 512, nothing larger measured: undecided
    ([(512, 0.1), (1024, 0.2)], 512, False),  # 1024 too slow: decided
    ([(512, 0.1), (2048, 0.2, "over_bound")], 512, False)])
def test_largest_realtime_goal_is_decided_only_by_the_rows_that_decide_it(rows, measured, passed):
    rows = [_row(r[0], "numba", 2, "snn", r[1], *r[2:]) for r in rows]
    goal = _goals(rows)["largest real-time DoF, 2 threads"]
    assert (goal["measured"], goal["passed"]) == (measured, passed)


def test_small_arms_goal_is_the_worst_dof_from_8_over_the_slope():
    """A fixed cost per cycle of 2 ms over a slope of 0.2 ms per joint: at 8 DoF the cost per
    joint-cycle is 0.2 + 2/8 = 0.45 ms, 2.25x the slope (the 4-DoF row does not count)."""
    dofs = [4, 8, 16, 64, 256, 1024]
    rows = [_row(d, "numba", 1, "snn", 0.002 + 2e-4 * d) for d in dofs]
    goal = _goals(rows)["every DoF >= 8, 1 thread: s per joint-cycle over the fit's slope"]
    slope = br.fit_line(dofs, [0.002 + 2e-4 * d for d in dofs])["s_per_joint_cycle"]
    assert slope == pytest.approx(2e-4, rel=1e-9)
    assert goal["measured"] == pytest.approx((2e-4 + 0.002 / 8) / 2e-4, rel=1e-9)
    assert goal["passed"] is False
    secs = [2e-4 * d * (1.1 if d == 8 else 1.0) for d in dofs]  # the 8-DoF row 10 % above
    goal = _goals([_row(d, "numba", 1, "snn", t) for d, t in zip(dofs, secs)])[
        "every DoF >= 8, 1 thread: s per joint-cycle over the fit's slope"]
    slope = br.fit_line(dofs, secs)["s_per_joint_cycle"]
    assert goal["measured"] == pytest.approx(2.2e-4 / slope, rel=1e-9)  # 8 DoF: 1.1 x 2e-4 / slope
    assert goal["passed"] is True
    assert _goals([_row(4, "numba", 1, "snn", 0.003)])[
        "every DoF >= 8, 1 thread: s per joint-cycle over the fit's slope"]["passed"] is None


def test_cost_over_the_floor_and_the_policy_call():
    """Per numba snn row, CPU seconds per joint-cycle over the run's floor (median and fastest
    cycle); the 13 and 64 DoF goals at 1.3 and the policy call's at 1.5 x 7 floors; the lines."""
    from dreach.bench import report
    floor = {"lanes": 16, "neurons_per_lane": 100, "drawn_sources_per_lane": 80,
             **{f"{u}_per_{k}": x for k, x in (("neuron_update", 2e-10), ("source_draw", 3e-10),
                                               ("source_hash", 4e-11), ("source_compare", 2e-10))
                for u, x in (("s", x), ("cycles", None))}}
    fjc = 150_000 * 2e-10 + 120_000 * 3e-10  # 6.6e-5 s per joint-cycle
    rows = [_row(13, "numba", 1, "snn", 0.002), _row(64, "numba", 1, "snn", 0.01),
            _row(13, "nest", 1, "snn", 0.5)]
    rows[0].update(cpu_sec_per_cycle=13 * 1.2 * fjc, cpu_min_s=13 * 1.1 * fjc)
    rows[1].update(cpu_sec_per_cycle=64 * 1.5 * fjc, cpu_min_s=64 * 1.25 * fjc)
    rows[2].update(cpu_sec_per_cycle=0.5, cpu_min_s=0.5)
    policy = {"joints": 7, "preset": "graded_precise", "calls": 40,
              "cpu_s_median": 7 * 1.4 * fjc, "cpu_s_best": 7 * 1.3 * fjc, "wall_s_median": 1e-3}
    s = br.summarize(rows, None, floor, policy)
    assert [(x["dof"], round(x["median"], 9), round(x["best"], 9)) for x in s["floor_ratios"]] \
        == [(13, 1.2, 1.1), (64, 1.5, 1.25)]
    goals = {g["goal"].split(":")[0]: g for g in s["goals"]}
    assert goals["paper preset, 13 DoF, 1 thread"]["passed"] is True
    g64 = goals["paper preset, 64 DoF, 1 thread"]
    assert g64["measured"] == pytest.approx(1.5) and g64["passed"] is False
    pol = goals["one 7-joint SNNPolicy call (default preset, frozen, 1 thread)"]
    assert pol["measured"] == pytest.approx(1.4) and pol["passed"] is True
    text = br.format_summary(s)
    assert "13 DoF 1t 1.20x (1.10x), 64 DoF 1t 1.50x (1.25x)" in text
    assert "1.40x (1.30x) 7 x the floor per joint-cycle" in text
    assert "policy call: not measured (X: y)" in "\n".join(report._over_floor_lines(
        {"policy_call": {"error": "X: y"}}))
    none = br.summarize(rows, None, None, None)
    assert none["floor_ratios"] == [] and none["policy_over_floor"] is None

"""What a ``bench-realtime`` run's rows add up to: per series the largest real-time DoF, the cost
per joint-cycle and how close it is to the machine; across series the ratios and the goals."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from .floor import floor_per_joint_cycle
from .policy_call import POLICY_JOINTS, policy_over_floor

PAPER_REALTIME_DOF = 13  # paper section IV-C / Fig. 10: NEST 2 on a 2014 desktop (docs/benchmarks.md)
GOAL_MS_PER_JOINT_CYCLE = 0.07  # the engine's cost goal (paper preset, 13 DoF, 1 thread)
SMALL_ARMS_FROM_DOF = 8  # from here up a DoF's cost per joint-cycle should be the fit's slope
FLOOR_GOAL_DOFS = (13, 64)  # per joint-cycle over the run's floor, paper preset, 1 thread
FLOOR_GOAL = 1.3
POLICY_GOAL = 1.5  # one POLICY_JOINTS-joint SNNPolicy call over POLICY_JOINTS x the floor


def fit_line(dofs: Sequence[float], secs: Sequence[float]) -> dict | None:
    """Least-squares sec_per_cycle = intercept + slope * dof, and its R^2 (None below 3 points)."""
    if len(dofs) < 3:
        return None
    x, y = np.asarray(dofs, float), np.asarray(secs, float)
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (intercept + slope * x)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else 1.0
    return {"s_per_joint_cycle": float(slope), "intercept_s": float(intercept), "r2": r2,
            "points": len(x)}


def series_name(backend: str, threads: int, loop: str, preset: str = "paper") -> str:
    """Label of one line of the figure, e.g. ``numba/1t/snn`` (``numba/1t/snn/dreach`` for a
    preset other than ``paper``)."""
    return f"{backend}/{threads}t/{loop}" + ("" if preset == "paper" else f"/{preset}")


def row_series(row: dict) -> str:
    """The series a row belongs to."""
    return series_name(row["backend"], row["threads"], row["loop"], row.get("preset", "paper"))


def _finite(value) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def series_limits(mine: list[dict], fit: dict | None, mhz: float | None) -> dict | None:
    """Cost of one joint-cycle of a series against the machine: seconds (the fit's slope, or the
    largest row's seconds per joint-cycle without a fit), CPU cycles at ``mhz`` x the threads the
    engine ran, and cycles per neuron update, random draw and synapse event; plus the largest
    row's phase breakdown where it has one."""
    if not mine:
        return None
    top = max(mine, key=lambda r: r["dof"])
    if fit is not None and fit["s_per_joint_cycle"] > 0:
        sec, source = fit["s_per_joint_cycle"], f"slope of the fit over {fit['points']} DoF"
    else:
        sec, source = top["sec_per_joint_cycle"], f"{top['dof']} DoF row / {top['dof']}"
    events = [r["synapse_events_per_joint_cycle"] for r in mine
              if _finite(r.get("synapse_events_per_joint_cycle"))]
    out = {"s_per_joint_cycle": sec, "from": source, "engine_threads": top.get("engine_threads"),
           "neuron_updates_per_joint_cycle": top.get("neuron_updates_per_joint_cycle"),
           "random_draws_per_joint_cycle": top.get("random_draws_per_joint_cycle"),
           "synapse_events_per_joint_cycle": float(np.mean(events)) if events else None}
    threads = top.get("engine_threads")
    cycles = sec * mhz * 1e6 * threads if mhz and _finite(threads) else None
    out["core_cycles_per_joint_cycle"] = cycles
    cpu = top.get("cpu_cycles_per_joint_cycle")  # the largest row, by process CPU time
    out["cpu_time"] = None if not _finite(cpu) else {
        "dof": top["dof"], "cycles_per_joint_cycle": cpu,
        "cycles_per_neuron_update": cpu / out["neuron_updates_per_joint_cycle"],
        "cycles_per_random_draw": cpu / out["random_draws_per_joint_cycle"]}
    for key, count in (("cycles_per_neuron_update", "neuron_updates_per_joint_cycle"),
                       ("cycles_per_random_draw", "random_draws_per_joint_cycle"),
                       ("cycles_per_synapse_event", "synapse_events_per_joint_cycle")):
        n = out[count]
        out[key] = cycles / n if cycles is not None and _finite(n) and n > 0 else None
    bd = [r for r in mine if _finite(r.get("t_neurons_frac"))]
    if bd:
        b = max(bd, key=lambda r: r["dof"])
        out["breakdown"] = {k: b[k] for k in (
            "dof", "t_neurons_frac", "t_sources_frac", "t_delivery_frac", "t_plasticity_frac",
            "neuron_phase_cycles_per_update", "source_phase_cycles_per_draw",
            "synapse_phase_cycles_per_event")}
    return out


def goal_budget(mhz: float | None, rows: list[dict]) -> dict | None:
    """What the goal of GOAL_MS_PER_JOINT_CYCLE leaves per item on one core of this clock."""
    ok = [r for r in rows if r["status"] == "ok" and r.get("preset", "paper") == "paper"
          and _finite(r.get("synapse_events_per_joint_cycle"))]
    if not mhz or not ok:
        return None
    cycles = GOAL_MS_PER_JOINT_CYCLE * 1e-3 * mhz * 1e6
    nu = ok[0]["neuron_updates_per_joint_cycle"]
    draws = ok[0]["random_draws_per_joint_cycle"]
    events = float(np.mean([r["synapse_events_per_joint_cycle"] for r in ok]))
    return {"ms_per_joint_cycle": GOAL_MS_PER_JOINT_CYCLE, "core_cycles_per_joint_cycle": cycles,
            "neuron_updates": nu, "random_draws": draws, "synapse_events": events,
            "cycles_per_item": cycles / (nu + draws + events)}


def floor_ratios(rows: list[dict], floor_jc: dict | None) -> list[dict]:
    """Per numba ``snn`` row: its process CPU seconds per joint-cycle (median cycle, and the
    fastest, as the floor is timed) over the run's floor of one joint-cycle (empty without it)."""
    if not floor_jc:
        return []
    out = []
    for r in rows:
        if (r["status"], r["backend"], r["loop"]) != ("ok", "numba", "snn") \
                or not _finite(r.get("cpu_sec_per_cycle")):
            continue
        best = r.get("cpu_min_s")
        out.append({"dof": r["dof"], "threads": r["threads"], "preset": r.get("preset", "paper"),
                    "median": r["cpu_sec_per_cycle"] / r["dof"] / floor_jc["s"],
                    "best": best / r["dof"] / floor_jc["s"] if _finite(best) else None})
    return out


def summarize(rows: list[dict], clock: dict | None = None, floor: dict | None = None,
              policy: dict | None = None) -> dict:
    """Largest real-time DoF, cost slope and limits per series, numba/NEST ratio per DoF, the
    cost against the floor, goals.

    ``clock``: :func:`dreach.bench.machine.cpu_clock` of the run (None: unknown). ``floor``:
    :func:`dreach.bench.floor.measure_floor` of the run (None: not measured). ``policy``:
    :func:`dreach.bench.policy_call.measure_policy_call` of the run (None: not measured)."""
    clock = clock or {"mhz": None, "source": "unknown"}
    ok = [r for r in rows if r["status"] == "ok"]
    series: dict[str, dict] = {}
    for r in rows:
        s = series.setdefault(row_series(r), {"largest_realtime_dof": None, "fit": None,
                                              "status": set(), "largest_realtime_dof_best": None,
                                              "limits": None})
        s["status"].add(r["status"])
    for name, s in series.items():
        mine = sorted((r for r in ok if row_series(r) == name), key=lambda r: r["dof"])
        rt = [r["dof"] for r in mine if r["rtf"] >= 1.0]
        s["largest_realtime_dof"] = max(rt) if rt else None
        best = [r["dof"] for r in mine if r["rtf_best"] >= 1.0]  # fastest cycle: load-robust
        s["largest_realtime_dof_best"] = max(best) if best else None
        s["fit"] = fit_line([r["dof"] for r in mine], [r["sec_per_cycle"] for r in mine])
        s["limits"] = series_limits(mine, s["fit"], clock["mhz"])
        s["status"] = sorted(s["status"])
    ratios = []
    by_key = {(r["dof"], r["threads"], r["loop"], r.get("preset", "paper"), r["backend"]): r
              for r in ok}
    for (dof, threads, loop, preset, backend), r in sorted(by_key.items()):
        other = by_key.get((dof, threads, loop, preset, "nest"))
        if backend == "numba" and other is not None:
            ratios.append({"dof": dof, "threads": threads, "loop": loop, "preset": preset,
                           "nest_over_numba": other["sec_per_cycle"] / r["sec_per_cycle"]})
    floor_jc = floor_per_joint_cycle(floor)
    over_floor = floor_ratios(rows, floor_jc)
    policy_ratio = policy_over_floor(policy, floor_jc)
    return {"series": series, "speed_ratio": ratios,
            "goals": goals(rows, series, ratios, over_floor, policy_ratio),
            "cpu_clock": clock, "goal_budget": goal_budget(clock["mhz"], rows), "floor": floor,
            "floor_per_joint_cycle": floor_jc, "floor_ratios": over_floor,
            "policy_call": policy, "policy_over_floor": policy_ratio,
            "paper_realtime_dof": PAPER_REALTIME_DOF}


def goals(rows: list[dict], series: dict, ratios: list[dict], over_floor: list[dict] | None = None,
          policy_ratio: dict | None = None) -> list[dict]:
    """The engine's goals, measured where this run has the rows (``passed`` None: not measured).

    All on numba ``--loop snn`` rows of preset ``paper`` unless a goal names another;
    ``over_floor``: :func:`floor_ratios`; ``policy_ratio``: :func:`.policy_call.policy_over_floor`."""
    ok = [r for r in rows if r["status"] == "ok"]

    def find(dof, backend, threads, loop, preset="paper"):
        return next((r for r in ok if (r["dof"], r["backend"], r["threads"], r["loop"],
                                       r.get("preset", "paper"))
                     == (dof, backend, threads, loop, preset)), None)

    out = []
    r13 = find(13, "numba", 1, "snn")
    out.append(("paper preset, 13 DoF, 1 thread: ms per joint-cycle",
                r13 and 1e3 * r13["sec_per_cycle"] / 13, "<=", GOAL_MS_PER_JOINT_CYCLE))
    out.append(("paper preset, 13 DoF, 1 thread: real-time factor", r13 and r13["rtf"], ">=",
                150.0))
    # preset dreach against paper: the largest DoF both were measured at, 1 thread
    both = [(r, find(r["dof"], "numba", 1, "snn")) for r in ok
            if (r["backend"], r["threads"], r["loop"], r.get("preset")) == ("numba", 1, "snn",
                                                                             "dreach")]
    both = [(d, p) for d, p in both if p is not None]
    pair = max(both, key=lambda x: x[0]["dof"], default=None)
    out.append(("preset dreach against paper, same DoF (the largest measured with both), 1 thread",
                pair and pair[0]["sec_per_cycle"] / pair[1]["sec_per_cycle"], "<=", 1.15))
    ratio13 = [x["nest_over_numba"] for x in ratios
               if (x["dof"], x["threads"], x["loop"], x["preset"]) == (13, 1, "snn", "paper")]
    out.append(("numba / NEST at 13 DoF, 1 thread each (NEST s per cycle over numba's)",
                ratio13[0] if ratio13 else None, ">=", 700.0))
    s2 = series.get("numba/2t/snn")
    best = (s2 or {}).get("largest_realtime_dof") or 0
    # decided only by a real-time row at >= 2048 DoF or a too-slow row at <= 2048 DoF
    slow = any((r["backend"], r["threads"], r["loop"], r.get("preset", "paper"))
               == ("numba", 2, "snn", "paper") and r["dof"] <= 2048
               and (r["status"] == "over_bound" or (r["status"] == "ok" and r["rtf"] < 1.0))
               for r in rows)
    out.append(("largest real-time DoF, 2 threads", best if best >= 2048 or slow else None, ">=",
                2048.0))
    one, two = find(1024, "numba", 1, "snn"), find(1024, "numba", 2, "snn")
    out.append(("2 threads against 1 at 1024 DoF (s per cycle on 1 over on 2)",
                one and two and one["sec_per_cycle"] / two["sec_per_cycle"], ">=", 1.85))
    pairs = [(find(6, "numba", t, "full"), find(6, "numba", t, "snn")) for t in (1, 2)]
    fr = [f["sec_per_cycle"] / s["sec_per_cycle"] for f, s in pairs if f and s]
    out.append(("full/snn seconds per cycle at 6 DoF (max over threads)",
                max(fr) if fr else None, "<=", 2.0))
    # NEST's closed loop (generators, Run, spikes, decode, arm, reward) over nest.Run alone
    nf = [r for r in ok if (r["backend"], r["loop"]) == ("nest", "full")
          and math.isfinite(r.get("start_over_run", math.nan))
          and math.isfinite(r.get("end_over_run", math.nan))]
    out.append(("NEST closed-loop cycle over nest.Run alone (max of the first and last cycles, "
                "max over rows)", max((max(r["start_over_run"], r["end_over_run"]) for r in nf),
                                      default=None), "<=", 1.3))
    # small arms: the seconds per joint-cycle of every DoF >= SMALL_ARMS_FROM_DOF over the slope
    # of its own series' fit (numba, 1 thread, paper); a fixed cost per cycle shows up here
    s1 = (series.get("numba/1t/snn") or {}).get("fit")
    small = [r for r in ok if (r["backend"], r["threads"], r["loop"], r.get("preset", "paper"))
             == ("numba", 1, "snn", "paper") and r["dof"] >= SMALL_ARMS_FROM_DOF]
    out.append((f"every DoF >= {SMALL_ARMS_FROM_DOF}, 1 thread: s per joint-cycle over the fit's "
                "slope (max over the rows)",
                max(r["sec_per_cycle"] / r["dof"] for r in small) / s1["s_per_joint_cycle"]
                if s1 and small and s1["s_per_joint_cycle"] > 0 else None, "<=", 1.2))
    for dof in FLOOR_GOAL_DOFS:
        x = next((f for f in over_floor or [] if (f["dof"], f["threads"], f["preset"])
                  == (dof, 1, "paper")), None)
        out.append((f"paper preset, {dof} DoF, 1 thread: CPU seconds per joint-cycle (median "
                    "cycle) over the run's floor", x and x["median"], "<=", FLOOR_GOAL))
    out.append((f"one {POLICY_JOINTS}-joint SNNPolicy call (default preset, frozen, 1 thread): CPU "
                f"seconds (median call) over {POLICY_JOINTS} x the run's floor per joint-cycle",
                policy_ratio and policy_ratio["median"], "<=", POLICY_GOAL))
    r2 = [s["fit"]["r2"] for n, s in series.items() if n.startswith("numba/") and s["fit"]]
    out.append(("cost linear in DoF: R^2 of the fit (min over numba series)",
                min(r2) if r2 else None, ">=", 0.98))
    result = []
    for text, value, op, need in out:
        passed = None if value is None else bool(value >= need if op == ">=" else value <= need)
        result.append({"goal": text, "measured": value, "need": f"{op} {need:g}", "passed": passed})
    return result

"""What ``bench-realtime`` writes and prints: bench.csv, bench.json, bench.png (the paper's
Fig. 10 style), bench.md, and the text lines of each row and of the summary.

Every figure cited here comes from the run itself, except the paper's 13 real-time DoF
(docs/benchmarks.md)."""

from __future__ import annotations

import csv
import hashlib
import math
from pathlib import Path

import numpy as np

from ..exceptions import DreachError
from ..files.io import (
    atomic_open,
    ensure_writable_dir,
    package_versions,
    read_json,
    write_json_atomic,
    write_text_atomic,
)
from ..files.outdir import OutputDir
from ..runs.plots import plot_realtime_factor
from ..spec import NetworkSpec
from .floor import floor_per_joint_cycle
from .policy_call import policy_over_floor
from .rows import EDGE_SHARE, ROW_FIELDS, empty_row, fill_limits, fill_sizes
from .summary import PAPER_REALTIME_DOF, row_series, summarize

OUTPUT_FILES = ("bench.csv", "bench.json", "bench.png", "bench.md")


def _clean(value):
    """JSON/CSV-friendly scalar: NaN -> None, numpy -> Python."""
    if isinstance(value, float | np.floating):
        return None if math.isnan(value) else float(value)
    if isinstance(value, np.integer):
        return int(value)
    return value


def jsonable(result: dict) -> dict:
    """``result`` with NaN as null (strict JSON)."""
    def walk(obj):
        if isinstance(obj, dict):
            return {str(k): walk(v) for k, v in obj.items()}
        if isinstance(obj, list | tuple):
            return [walk(v) for v in obj]
        return _clean(obj)

    return walk(result)


def write_outputs(result: dict, out_dir: Path, owned=None) -> list[Path]:
    """``bench.csv`` (one row per measurement), ``bench.json`` (rows, summary, versions),
    ``bench.png`` (Fig. 10 style) and ``bench.md`` (the table), each written atomically.

    ``owned``: the :class:`~dreach.files.outdir.OutputDir` from :func:`claim_out_dir` (files registered
    in its manifest before they are written)."""
    out_dir = ensure_writable_dir(Path(out_dir))
    if owned is not None:
        for name in OUTPUT_FILES:
            owned.path(name)
    csv_path, json_path = out_dir / "bench.csv", out_dir / "bench.json"
    png_path, md_path = out_dir / "bench.png", out_dir / "bench.md"
    with atomic_open(csv_path) as handle:
        writer = csv.DictWriter(handle, fieldnames=ROW_FIELDS, lineterminator="\n")
        writer.writeheader()
        for row in result["rows"]:
            writer.writerow({k: _csv_cell(row.get(k, math.nan)) for k in ROW_FIELDS})
    meta = jsonable(result)  # a replotted file keeps the versions it was measured with
    meta.setdefault("versions", package_versions("numpy", "numba", "nest-simulator", "pybullet"))
    write_json_atomic(json_path, meta)
    plot_rtf(result["rows"], png_path)
    write_text_atomic(md_path, markdown_table(result))
    if owned is not None:
        owned.update(status="interrupted" if result["summary"].get("interrupted") else "complete")
        owned.release()
    return [csv_path, json_path, png_path, md_path]


def _csv_cell(value):
    value = _clean(value)
    if value is None:
        return ""
    return f"{value:.6g}" if isinstance(value, float) else value


def rtf_series(rows: list[dict]) -> dict[str, tuple[list[tuple[int, float, str]], list[str]]]:
    """Per series (sorted by name): its measured (dof, rtf, status) points by DoF (status ok or
    over_bound) and, for a series with none, the statuses of its rows (the legend says why)."""
    out = {}
    for name in sorted({row_series(r) for r in rows}):
        mine = sorted((r for r in rows if row_series(r) == name
                       and r["status"] in ("ok", "over_bound") and _clean(r["rtf"]) is not None),
                      key=lambda r: r["dof"])
        out[name] = ([(r["dof"], r["rtf"], r["status"]) for r in mine],
                     [] if mine else sorted({r["status"] for r in rows if row_series(r) == name}))
    return out


def plot_rtf(rows: list[dict], path: Path) -> None:
    """Real-time factor against DoF, log-log, one line per series; rtf = 1 and the paper marked."""
    dofs = sorted({r["dof"] for r in rows if r["dof"] & (r["dof"] - 1) == 0})  # powers of 2
    plot_realtime_factor(rtf_series(rows), dofs, PAPER_REALTIME_DOF, path)


def _fmt(value, spec: str) -> str:
    value = _clean(value)
    return "-" if value is None else format(value, spec)


def _pct(value) -> str:
    value = _clean(value)
    return "-" if value is None else f"{100 * value:.0f}%"


def format_row(row: dict) -> str:
    """One line of the table."""
    preset = "" if row.get("preset", "paper") == "paper" else f" {row['preset']}"
    line = (f"{row['dof']:>5} {row['backend']:<6} {row['threads']:>2}t {row['loop']:<4}{preset} "
            f"{row['status']:<10} build {_fmt(row['build_s'], '8.3f')} s  "
            f"{_fmt(row['sec_per_cycle'], '10.3e')} s/cycle "
            f"[{_fmt(row['p10_s'], '.2e')}, {_fmt(row['p90_s'], '.2e')}]  "
            f"rtf {_fmt(row['rtf'], '9.3g')}  {_fmt(row['neuron_updates_per_s'], '.3g')} nu/s  "
            f"{_fmt(row['synapse_events_per_s'], '.3g')} se/s  "
            f"{_fmt(row['peak_rss_mb'], '.0f')} MiB  load {_fmt(row['load_1min'], '.1f')}")
    if row["n_cycles"]:
        line += (f"  first/last {EDGE_SHARE:.0%} {_fmt(row['start_sec_per_cycle'], '.3e')}/"
                 f"{_fmt(row['end_sec_per_cycle'], '.3e')} s")
    if _clean(row["run_sec_per_cycle"]) is not None:
        line += (f"  simulator call alone {_fmt(row['run_sec_per_cycle'], '.3e')} s, cycle / call "
                 f"first/last {_fmt(row['start_over_run'], '.3f')}/{_fmt(row['end_over_run'], '.3f')}")
    if row["n_cycles"]:
        line += (f"  per joint-cycle {_fmt(row['sec_per_joint_cycle'] * 1e3, '.3g')} ms for "
                 f"{_fmt(row['neuron_updates_per_joint_cycle'], '.0f')} nu, "
                 f"{_fmt(row['random_draws_per_joint_cycle'], '.0f')} draws, "
                 f"{_fmt(row['synapse_events_per_joint_cycle'], '.0f')} se: "
                 + (f"{_fmt(row['cycles_per_neuron_update'], '.3g')} CPU cycles/nu, "
                    f"{_fmt(row['cycles_per_random_draw'], '.3g')}/draw, "
                    f"{_fmt(row['cycles_per_synapse_event'], '.3g')}/se "
                    f"at {_fmt(row['cpu_mhz'], '.0f')} MHz x {row['engine_threads']} thread(s); "
                    f"by CPU time {_fmt(row['cpu_cycles_per_joint_cycle'], '.3g')} cycles per "
                    "joint-cycle"
                    if _clean(row["cpu_mhz"]) is not None else "CPU clock unknown"))
    if _clean(row.get("t_neurons_frac")) is not None:
        line += (f"  breakdown: neurons {_pct(row['t_neurons_frac'])} "
                 f"({_fmt(row['neuron_phase_cycles_per_update'], '.3g')} cyc/nu), sources "
                 f"{_pct(row['t_sources_frac'])} ({_fmt(row['source_phase_cycles_per_draw'], '.3g')}"
                 f" cyc/draw), delivery {_pct(row['t_delivery_frac'])}, plasticity "
                 f"{_pct(row['t_plasticity_frac'])} "
                 f"({_fmt(row['synapse_phase_cycles_per_event'], '.3g')} cyc/se)")
    return line + (f"  ({row['note']})" if row["note"] else "")


def _clock_line(summary: dict) -> str:
    clock = summary.get("cpu_clock") or {"mhz": None, "source": "unknown"}
    if clock["mhz"] is None:
        return f"CPU clock: unknown ({clock['source']}): no CPU cycles per item"
    return f"CPU clock: {clock['mhz']:.0f} MHz, from {clock['source']}"


def _limits_line(name: str, lim: dict, pad: int = 15) -> str:
    text = (f"{name:<{pad}} {lim['s_per_joint_cycle'] * 1e3:.3g} ms per joint-cycle ({lim['from']}) "
            f"for {_fmt(lim['neuron_updates_per_joint_cycle'], '.0f')} neuron updates, "
            f"{_fmt(lim['random_draws_per_joint_cycle'], '.0f')} random draws, "
            f"{_fmt(lim['synapse_events_per_joint_cycle'], '.0f')} synapse events")
    if lim["core_cycles_per_joint_cycle"] is not None:
        text += (f" = {lim['core_cycles_per_joint_cycle']:.3g} CPU cycles on "
                 f"{lim['engine_threads']} thread(s): {_fmt(lim['cycles_per_neuron_update'], '.3g')}"
                 f" per neuron update, {_fmt(lim['cycles_per_random_draw'], '.3g')} per draw, "
                 f"{_fmt(lim['cycles_per_synapse_event'], '.3g')} per synapse event")
    c = lim.get("cpu_time")
    if c:
        text += (f"; by CPU time at {c['dof']} DoF {c['cycles_per_joint_cycle']:.3g} cycles per "
                 f"joint-cycle, {c['cycles_per_neuron_update']:.3g} per neuron update, "
                 f"{c['cycles_per_random_draw']:.3g} per draw")
    b = lim.get("breakdown")
    if b:
        text += (f"; at {b['dof']} DoF neurons {_pct(b['t_neurons_frac'])} "
                 f"({_fmt(b['neuron_phase_cycles_per_update'], '.3g')} cycles per update), "
                 f"sources {_pct(b['t_sources_frac'])} "
                 f"({_fmt(b['source_phase_cycles_per_draw'], '.3g')} per draw), delivery "
                 f"{_pct(b['t_delivery_frac'])}, plasticity {_pct(b['t_plasticity_frac'])} "
                 f"({_fmt(b['synapse_phase_cycles_per_event'], '.3g')} per synapse event)")
    return text


def _budget_line(summary: dict) -> str | None:
    g = summary.get("goal_budget")
    if not g:
        return None
    return (f"limit: the goal of {g['ms_per_joint_cycle']:g} ms per joint-cycle is "
            f"{g['core_cycles_per_joint_cycle']:.3g} CPU cycles of one core for "
            f"{g['neuron_updates']:.0f} neuron updates + {g['random_draws']:.0f} random draws + "
            f"{g['synapse_events']:.0f} synapse events: {g['cycles_per_item']:.2f} cycles per item")


def _floor_line(summary: dict) -> str | None:
    f, j = summary.get("floor"), summary.get("floor_per_joint_cycle")
    if not f:
        return None
    if "error" in f:
        return f"floor: not measured ({f['error']})"
    c = {k: f.get(f"cycles_per_{k}") for k in ("neuron_update", "source_draw", "source_hash",
                                               "source_compare")}
    unit, scale = ("cycles", c) if all(c.values()) else (
        "ns", {k: 1e9 * f[f"s_per_{k}"] for k in c})
    text = (f"floor: the kernel's neuron update alone {scale['neuron_update']:.3g} {unit} per "
            f"update, its source draw alone {scale['source_draw']:.3g} (hash "
            f"{scale['source_hash']:.3g}, compares {scale['source_compare']:.3g}), "
            f"{f['lanes']} lanes in cache")
    if j:
        text += (f": the {j['neuron_updates']} iaf updates and {j['source_draws']} draws of a "
                 f"joint-cycle take {1e3 * j['s']:.3g} ms before any spike, synapse or "
                 f"plasticity work")
        g = summary.get("goal_budget")
        if g:
            text += f" (the goal: {g['ms_per_joint_cycle']:g} ms for all of it)"
    return text


def _over_floor_lines(summary: dict) -> list[str]:
    """The numba rows' cost per joint-cycle over the floor, and the policy call's."""
    lines = []
    fr = summary.get("floor_ratios") or []
    if fr:
        lines.append("over the floor (CPU seconds per joint-cycle / the floor's; median cycle, "
                     "fastest in brackets): " + ", ".join(
                         f"{x['dof']} DoF {x['threads']}t"
                         + ("" if x["preset"] == "paper" else f" {x['preset']}")
                         + f" {x['median']:.2f}x ({_fmt(x['best'], '.2f')}x)" for x in fr))
    p, r = summary.get("policy_call"), summary.get("policy_over_floor")
    if p and "error" in p:
        lines.append(f"policy call: not measured ({p['error']})")
    elif p:
        text = (f"policy call: one {p['joints']}-joint SNNPolicy ({p['preset']}, frozen, 1 thread) "
                f"{1e3 * p['cpu_s_median']:.3g} ms CPU (fastest {1e3 * p['cpu_s_best']:.3g} ms, "
                f"wall {1e3 * p['wall_s_median']:.3g} ms) over {p['calls']} calls")
        if r:
            text += (f": {r['median']:.2f}x ({r['best']:.2f}x) {p['joints']} x the floor per "
                     f"joint-cycle ({1e3 * r['floor_s']:.3g} ms)")
        lines.append(text)
    return lines


def format_summary(summary: dict) -> str:
    """Largest real-time DoF per series, slopes, limits, ratios, goals, and the paper's figure."""
    lines = ["series          real-time up to DoF (median / best cycle)   s per joint-cycle (R^2)"]
    for name, s in summary["series"].items():
        fit = s["fit"]
        slope = f"{fit['s_per_joint_cycle']:.3e} (R^2 {fit['r2']:.4f})" if fit else "-"
        rt = f"{s['largest_realtime_dof'] or '-'} / {s['largest_realtime_dof_best'] or '-'}"
        lines.append(f"{name:<15} {rt:>41}   {slope}")
    lines.append(f"paper (NEST 2, 2014 desktop): {PAPER_REALTIME_DOF} DoF in real time (Fig. 10)")
    lines.append(_clock_line(summary))
    lines += [_limits_line(name, s["limits"]) for name, s in summary["series"].items()
              if s.get("limits")]
    budget = _budget_line(summary)
    if budget:
        lines.append(budget)
    floor = _floor_line(summary)
    if floor:
        lines.append(floor)
    lines += _over_floor_lines(summary)
    if summary["speed_ratio"]:
        lines.append("NEST / numba seconds per cycle: " + ", ".join(
            f"{x['dof']} DoF {x['threads']}t {x['loop']}"
            + ("" if x.get("preset", "paper") == "paper" else f" {x['preset']}")
            + f": {x['nest_over_numba']:.0f}x" for x in summary["speed_ratio"]))
    for g in summary["goals"]:
        mark = {True: "PASS", False: "FAIL", None: "n/a "}[g["passed"]]
        lines.append(f"[{mark}] {g['goal']} {g['need']}: measured {_fmt(g['measured'], '.4g')}")
    return "\n".join(lines)


def pivot_table(rows: list[dict]) -> str:
    """Markdown: one line per DoF, one column per series: seconds per cycle (rtf)."""
    names = list(dict.fromkeys(row_series(r) for r in rows))
    by = {(r["dof"], row_series(r)): r for r in rows}
    lines = ["| DoF | " + " | ".join(f"{n} s/cycle (rtf)" for n in names) + " |",
             "|---:|" + "---:|" * len(names)]
    for dof in sorted({r["dof"] for r in rows}):
        cells = []
        for n in names:
            r = by.get((dof, n))
            if r is None or r["status"] not in ("ok", "over_bound") or not r["n_cycles"]:
                cells.append(r["status"] if r is not None else "")
            else:
                mark = " over bound" if r["status"] == "over_bound" else ""
                cells.append(f"{r['sec_per_cycle']:.3g} ({r['rtf']:.3g}){mark}")
        lines.append(f"| {dof} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def markdown_table(result: dict) -> str:
    """The rows, the series, the limits and the goals as Markdown (``bench.md``, for the docs)."""
    rows, summary = result["rows"], result["summary"]
    has_bd = any(_clean(r.get("t_neurons_frac")) is not None for r in rows)
    head = ("| DoF | backend | threads | loop | preset | status | build s | s/cycle (median) "
            "| p10-p90 s | RTF | neuron upd/s | syn events/s | peak RSS MiB | load "
            "| ms/joint-cycle | CPU cycles per neuron upd / draw / syn event "
            "| CPU-time cycles per joint-cycle |")
    rule = "|---:|---|---:|---|---|---|---:|---:|---|---:|---:|---:|---:|---:|---:|---|---:|"
    if has_bd:
        head += " neurons / sources / delivery / plasticity |"
        rule += "---|"
    lines = [pivot_table(rows), head, rule]
    skipped: dict[str, tuple[int, str]] = {}
    for r in rows:
        if r["note"].startswith("not "):  # not run / not built: one line per series below
            skipped.setdefault(row_series(r), (r["dof"], r["note"]))
            continue
        measured = r["status"] in ("ok", "over_bound") and r["n_cycles"]
        spread = f"{_fmt(r['p10_s'], '.3g')}-{_fmt(r['p90_s'], '.3g')}" if measured else "-"
        per_jc = _clean(r.get("sec_per_joint_cycle"))
        cyc = (f"{_fmt(r.get('cycles_per_neuron_update'), '.3g')} / "
               f"{_fmt(r.get('cycles_per_random_draw'), '.3g')} / "
               f"{_fmt(r.get('cycles_per_synapse_event'), '.3g')}") if measured else "-"
        line = (f"| {r['dof']} | {r['backend']} | {r['threads']} | {r['loop']} | "
                f"{r.get('preset', 'paper')} | {r['status']} | "
                f"{_fmt(r['build_s'], '.3f')} | {_fmt(r['sec_per_cycle'], '.4g')} | {spread} | "
                f"{_fmt(r['rtf'], '.3g')} | {_fmt(r['neuron_updates_per_s'], '.3g')} | "
                f"{_fmt(r['synapse_events_per_s'], '.3g')} | {_fmt(r['peak_rss_mb'], '.0f')} | "
                f"{_fmt(r['load_1min'], '.1f')} | "
                f"{'-' if per_jc is None else format(1e3 * per_jc, '.3g')} | {cyc} | "
                f"{_fmt(r.get('cpu_cycles_per_joint_cycle'), '.3g')} |")
        if has_bd:
            line += (" " + " / ".join(_pct(r.get(k)) for k in (
                "t_neurons_frac", "t_sources_frac", "t_delivery_frac", "t_plasticity_frac")) + " |")
        lines.append(line)
    lines += [f"\n{name}: from {dof} DoF on {note}." for name, (dof, note) in skipped.items()]
    lines += ["", "| series | largest real-time DoF (median) | (best cycle) | s per joint-cycle "
              "| intercept s | R^2 |", "|---|---:|---:|---:|---:|---:|"]
    for name, ser in summary["series"].items():
        fit = ser["fit"] or {}
        lines.append(f"| {name} | {ser['largest_realtime_dof'] or '-'} | "
                     f"{ser['largest_realtime_dof_best'] or '-'} | "
                     f"{_fmt(fit.get('s_per_joint_cycle', math.nan), '.3e')} | "
                     f"{_fmt(fit.get('intercept_s', math.nan), '.3g')} | "
                     f"{_fmt(fit.get('r2', math.nan), '.4f')} |")
    lines += ["", _clock_line(summary) + "."]
    lines += [f"- {_limits_line(name, s['limits'], pad=0)}" for name, s in summary["series"].items()
              if s.get("limits")]
    budget = _budget_line(summary)
    if budget:
        lines.append(f"- {budget}")
    floor = _floor_line(summary)
    if floor:
        lines.append(f"- {floor}")
    lines += [f"- {x}" for x in _over_floor_lines(summary)]
    lines += ["", "| goal | need | measured | result |", "|---|---|---:|---|"]
    for g in summary["goals"]:
        mark = {True: "pass", False: "FAIL", None: "not measured"}[g["passed"]]
        lines.append(f"| {g['goal']} | {g['need']} | {_fmt(g['measured'], '.4g')} | {mark} |")
    return "\n".join(lines) + "\n"


def claim_out_dir(out_dir: Path, config, overwrite: bool = False):
    """Own ``out_dir`` for this bench before it starts (refuses another run's outputs without
    ``overwrite``; see :class:`dreach.files.outdir.OutputDir`)."""
    sha = hashlib.sha256(repr(config).encode()).hexdigest()
    return OutputDir.claim(out_dir, "bench-realtime", sha, overwrite=overwrite, planned=OUTPUT_FILES,
                           resumable=False)


MAX_BENCH_JSON_BYTES = 64_000_000


def _old_part(path: Path, old_summary: dict, key: str) -> dict | None:
    """A replotted file's ``summary.floor`` or ``summary.policy_call`` (None: absent), checked by
    computing and formatting what the outputs take from it; DreachError naming the field."""
    value = old_summary.get(key)
    if value is None:
        return None
    try:
        if not isinstance(value, dict):
            raise TypeError(f"a {type(value).__name__}, not an object")
        if key == "floor":
            _floor_line({"floor": value, "floor_per_joint_cycle": floor_per_joint_cycle(value)})
        else:
            _over_floor_lines({"policy_call": value,
                               "policy_over_floor": policy_over_floor(value, {"s": 1.0})})
    except (KeyError, TypeError, ValueError, ZeroDivisionError) as exc:
        raise DreachError(f"{path}: --replot: summary.{key}: not as bench-realtime writes it "
                          f"({type(exc).__name__}: {exc})") from None
    return value


def load_result(path: Path) -> dict:
    """An earlier run's ``bench.json`` as ``{rows, summary}`` in today's row schema, the summary
    recomputed from its rows (for ``--replot``). Columns an older file lacks are derived from its
    rows where they can be (sizes, work per joint-cycle); the CPU cycles only where the file
    recorded the clock. Raises DreachError naming the file on anything else."""
    path = Path(path)
    data = read_json(path, "--replot bench.json", MAX_BENCH_JSON_BYTES, DreachError)
    try:
        old_rows, old_summary = data["rows"], data["summary"]
        if not isinstance(old_rows, list) or not old_rows or not isinstance(old_summary, dict):
            raise TypeError
    except FileNotFoundError:
        raise DreachError(f"{path}: --replot: file not found") from None
    except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError):
        raise DreachError(f"{path}: --replot: not a bench-realtime bench.json (needs 'rows', a "
                          "non-empty list, and 'summary')") from None
    config = old_summary.get("config") or {}
    clock = old_summary.get("cpu_clock") or {
        "mhz": None, "source": "not recorded in the replotted file"}
    default_preset = config.get("preset", "paper")
    rows = []
    for i, old in enumerate(old_rows):
        try:
            row = empty_row(int(old["dof"]), str(old["backend"]), int(old["threads"]),
                            str(old["loop"]), str(old.get("preset") or default_preset))
            row.update({k: (math.nan if v is None else v) for k, v in old.items() if k in row})
            row["status"], row["note"] = str(row["status"]), str(row["note"] or "")
            if row["status"] in ("ok", "over_bound") and row["n_cycles"]:
                net = NetworkSpec(preset=row["preset"])
                if _clean(row["poisson_sources"]) is None:
                    fill_sizes(row, net)
                if _clean(row["cpu_mhz"]) is None and clock.get("mhz"):
                    row["cpu_mhz"] = clock["mhz"]
                fill_limits(row, net)
        except (KeyError, TypeError, ValueError) as exc:
            raise DreachError(f"{path}: --replot: row {i}: {type(exc).__name__}: {exc}") from None
        rows.append(row)
    summary = summarize(rows, clock, _old_part(path, old_summary, "floor"),
                        _old_part(path, old_summary, "policy_call"))
    for key in ("jit_warmup_s", "interrupted", "load_avg_1min", "config"):
        if key in old_summary:
            summary[key] = old_summary[key]
    summary["replotted_from"] = str(path)
    out = {"rows": rows, "summary": summary}
    if "versions" in data:
        out["versions"] = data["versions"]
    return out

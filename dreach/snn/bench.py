"""Engine benchmark: seconds per 150 ms cycle, real-time factor, numba vs NEST, where time goes."""

from __future__ import annotations

import csv
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..spec import NetworkSpec

FIELDS = (
    "dof", "backend", "threads", "build_s", "sec_per_cycle", "sec_per_cycle_min", "rtf", "rtf_best",
    "neuron_updates_per_s",
    "synapse_events_per_s", "spikes_per_cycle", "t_neurons_frac", "t_delivery_frac",
    "t_plasticity_frac", "speedup_vs_nest", "measured_cycles", "note",
)


def _silent_spec(net: NetworkSpec) -> NetworkSpec:
    """The same network with every Poisson source off: only neuron updates (and the STICK block)."""
    d = net.model_dump()
    d["state_drive"]["rate_hz"] = 0.0
    d["reward_drive"]["rate_hz"] = 0.0
    d["exploration"]["rate_hz"] = 0.0
    return NetworkSpec.model_validate(d)


def _drive_cycles(eng, n_cycles: int, rs: np.random.Generator, plastic: bool, timed: bool):
    """Run cycles with towards-like random rewards; return per-cycle wall times and event counts."""
    shape = (eng.n_batch, eng.n_joints)
    angle = np.zeros(shape)
    target = rs.uniform(-90, 90, shape)
    times, pre, post = [], 0, 0
    for _ in range(n_cycles):
        r_up = (rs.random(shape) < 0.5).astype(float)
        r_dn = (rs.random(shape) < 0.5).astype(float)
        pl = np.full(eng.n_batch, plastic)
        t0 = time.perf_counter()
        res = eng.step(angle, target, r_up, r_dn, pl)
        times.append(time.perf_counter() - t0)
        angle = np.clip(angle + res.delta_deg, -180, 180)
        if timed:
            pc = eng.population_counts()
            pre += int(pc[..., 0:2].sum())
            post += int(pc[..., 2:4].sum())
    return np.array(times), pre, post


def _bench_numba(net: NetworkSpec, dof: int, cycles: int, seed: int) -> dict:
    import numba

    from .network import JointNetworks

    t0 = time.perf_counter()
    eng = JointNetworks(net, 1, dof, [seed])
    build_s = time.perf_counter() - t0
    rs = np.random.default_rng(seed)
    _drive_cycles(eng, 2, rs, True, False)  # compile / load the cache, leave the initial state
    t_full, pre, post = _drive_cycles(eng, cycles, rs, True, True)
    t_frozen, _, _ = _drive_cycles(eng, max(3, cycles // 2), rs, False, False)
    silent = JointNetworks(_silent_spec(net), 1, dof, [seed])
    _drive_cycles(silent, 1, rs, True, False)
    t_silent, _, _ = _drive_cycles(silent, max(3, cycles // 2), rs, True, False)
    sec = float(np.median(t_full))
    best = float(t_full.min())  # the breakdown uses each variant's fastest cycle (load-robust)
    f_neu = min(1.0, float(t_silent.min()) / best)
    f_pla = max(0.0, (best - float(t_frozen.min())) / best)
    n_neurons = eng.n_iaf + 9
    events = (pre * eng.n_post + post * eng.n_pre) / cycles
    return {
        "dof": dof, "backend": "numba", "threads": numba.get_num_threads(), "build_s": build_s,
        "sec_per_cycle": sec, "rtf": net.step_ms / 1000.0 / sec,
        "sec_per_cycle_min": float(t_full.min()), "rtf_best": net.step_ms / 1000.0 / t_full.min(),
        "neuron_updates_per_s": dof * n_neurons * eng.n_steps / sec,
        "synapse_events_per_s": events / sec, "spikes_per_cycle": (pre + post) / cycles,
        "t_neurons_frac": f_neu, "t_delivery_frac": max(0.0, 1.0 - f_neu - f_pla),
        "t_plasticity_frac": f_pla, "measured_cycles": cycles, "note": "",
    }


def _bench_nest(net: NetworkSpec, dof: int, cycles: int, seed: int, threads: int) -> dict:
    from .nest_backend import NestJointNetworks

    t0 = time.perf_counter()
    eng = NestJointNetworks(net, 1, dof, [seed], threads=threads)
    build_s = time.perf_counter() - t0
    rs = np.random.default_rng(seed)
    _drive_cycles(eng, 1, rs, True, False)
    t_full, pre, post = _drive_cycles(eng, cycles, rs, True, True)
    sec = float(np.median(t_full))
    a = eng.aux
    return {
        "dof": dof, "backend": "nest", "threads": threads, "build_s": build_s,
        "sec_per_cycle": sec, "rtf": net.step_ms / 1000.0 / sec,
        "sec_per_cycle_min": float(t_full.min()), "rtf_best": net.step_ms / 1000.0 / t_full.min(),
        "neuron_updates_per_s": dof * (a.n_iaf + 9) * a.n_steps / sec,
        "synapse_events_per_s": (pre * a.n_post + post * a.n_pre) / cycles / sec,
        "spikes_per_cycle": (pre + post) / cycles, "t_neurons_frac": float("nan"),
        "t_delivery_frac": float("nan"), "t_plasticity_frac": float("nan"),
        "measured_cycles": cycles,
        "note": "whole step incl. setting the spike generators (NEST Run is most of it)",
    }


def bench_engine(
    dofs: Sequence[int] = (1, 6, 13, 1000),
    backends: Sequence[str] = ("numba", "nest"),
    cycles: int = 20,
    nest_cycles: int = 5,
    nest_max_dof: int = 32,
    nest_threads: int = 1,
    seed: int = 0,
    net: NetworkSpec | None = None,
) -> list[dict]:
    """Time the engines on the default network (plasticity on, random rewards); one row each.

    NEST is timed for ``nest_cycles`` cycles up to ``nest_max_dof`` joints; beyond that its time
    is extrapolated linearly from the largest measured size (a lower bound: NEST's cost per joint
    grows with the joint count) and the row says so.
    """
    net = net or NetworkSpec()
    rows: list[dict] = []
    nest_rows: dict[int, dict] = {}
    for dof in dofs:
        if "numba" in backends:
            rows.append(_bench_numba(net, dof, cycles, seed))
        if "nest" in backends:
            if dof <= nest_max_dof:
                row = _bench_nest(net, dof, nest_cycles, seed, nest_threads)
            else:
                measured = [d for d in nest_rows if not nest_rows[d]["note"].startswith("extra")]
                if not measured:
                    row = _bench_nest(net, min(dof, nest_max_dof), nest_cycles, seed, nest_threads)
                    measured = [row["dof"]]
                    nest_rows[row["dof"]] = row
                base = nest_rows[max(measured)]
                sec = base["sec_per_cycle"] * dof / base["dof"]
                sec_min = base["sec_per_cycle_min"] * dof / base["dof"]
                row = {**base, "dof": dof, "build_s": float("nan"), "sec_per_cycle": sec,
                       "rtf": net.step_ms / 1000.0 / sec, "measured_cycles": 0,
                       "sec_per_cycle_min": sec_min, "rtf_best": net.step_ms / 1000.0 / sec_min,
                       "neuron_updates_per_s": base["neuron_updates_per_s"],
                       "synapse_events_per_s": base["synapse_events_per_s"],
                       "note": f"extrapolated linearly from {base['dof']} joints (lower bound)"}
            nest_rows[dof] = row
            rows.append(row)
    for row in rows:
        nr = nest_rows.get(row["dof"])
        row["speedup_vs_nest"] = (nr["sec_per_cycle"] / row["sec_per_cycle"]
                                  if nr is not None else float("nan"))
    return rows


def format_table(rows: list[dict]) -> str:
    """The benchmark rows as a fixed-width text table."""
    head = (f"{'dof':>5} {'backend':>7} {'thr':>3} {'build_s':>8} {'s/cycle':>10} {'RTF':>9} "
            f"{'RTF best':>9} "
            f"{'neuron upd/s':>13} {'syn ev/s':>10} {'neu%':>5} {'deliv%':>6} {'plast%':>6} "
            f"{'x NEST':>7}")
    lines = [head]
    for r in rows:
        def pct(x):
            return "  -" if x != x else f"{100 * x:5.0f}"
        lines.append(
            f"{r['dof']:>5} {r['backend']:>7} {r['threads']:>3} {r['build_s']:>8.2f} "
            f"{r['sec_per_cycle']:>10.5f} {r['rtf']:>9.2f} {r['rtf_best']:>9.2f} "
            f"{r['neuron_updates_per_s']:>13.3g} "
            f"{r['synapse_events_per_s']:>10.3g} {pct(r['t_neurons_frac']):>5} "
            f"{pct(r['t_delivery_frac']):>6} {pct(r['t_plasticity_frac']):>6} "
            f"{r['speedup_vs_nest']:>7.1f}"
            + (f"  ({r['note']})" if r["note"].startswith("extra") else "")
        )
    return "\n".join(lines)


def write_csv(rows: list[dict], path: str | Path) -> None:
    """Write the rows as CSV (atomically)."""
    from ..io import atomic_open

    with atomic_open(Path(path), "w") as fh:
        w = csv.DictWriter(fh, fieldnames=list(FIELDS))
        w.writeheader()
        for r in rows:
            w.writerow({k: r.get(k, "") for k in FIELDS})

"""The one row schema of ``bench-realtime``: every measured (DoF, loop, threads, preset, backend)
is one row with these columns, whatever was measured (the breakdown columns stay NaN without it).
"""

from __future__ import annotations

import math

import numpy as np

from ..spec import NetworkSpec
from .plan import network_sizes, poisson_sources

ROW_FIELDS = [
    "order", "dof", "backend", "threads", "loop", "preset", "status", "note", "n_cycles", "build_s",
    "sec_per_cycle", "p10_s", "p90_s", "rtf", "min_s", "rtf_best", "snn_sec_per_cycle",
    "neurons", "plastic_synapses", "poisson_sources",
    "spikes_per_cycle", "sensory_spikes", "action_spikes", "reward_spikes",
    "neuron_updates_per_s", "synapse_events_per_s", "peak_rss_mb", "rss_added_mb", "load_1min",
    "run_sec_per_cycle", "start_sec_per_cycle", "end_sec_per_cycle", "start_over_run",
    "end_over_run",
    # the machine's limit beside the result: work per joint-cycle and CPU cycles per item
    "engine_threads", "cpu_mhz", "sec_per_joint_cycle", "neuron_updates_per_joint_cycle",
    "synapse_events_per_joint_cycle", "random_draws_per_joint_cycle", "core_cycles_per_joint_cycle",
    "cycles_per_neuron_update", "cycles_per_random_draw", "cycles_per_synapse_event",
    "cpu_sec_per_cycle", "cpu_min_s", "cpu_cycles_per_joint_cycle",
    # --breakdown (numba, --loop snn): shares of the cycle and CPU cycles per item of each phase
    "breakdown_cpu_s", "t_neurons_frac", "t_sources_frac", "t_delivery_frac", "t_plasticity_frac",
    "neuron_phase_cycles_per_update", "source_phase_cycles_per_draw",
    "synapse_phase_cycles_per_event",
]
TEXT_FIELDS = ("backend", "loop", "preset", "status", "note")
# start_/end_sec_per_cycle: median over the first / last EDGE_SHARE of the timed cycles (a flat
# cost per cycle gives equal figures); run_sec_per_cycle: the engine's own simulation call alone
# (nest.Run on the NEST backend, which reports it as ``last_run_s``), median per cycle;
# start_/end_over_run: median of (cycle / that call) over the same first / last cycles, a figure
# that other load on the machine moves much less than the seconds.
EDGE_SHARE = 0.1
BREAKDOWN_FIELDS = ("t_neurons_frac", "t_sources_frac", "t_delivery_frac", "t_plasticity_frac")


def empty_row(dof: int, backend: str, threads: int, loop: str, preset: str = "paper") -> dict:
    """A row of the schema with its key filled and every figure NaN (status and note empty)."""
    row = dict.fromkeys(ROW_FIELDS, math.nan)
    row.update(dof=dof, backend=backend, threads=threads, loop=loop, preset=preset, status="",
               note="", n_cycles=0)
    return row


def synapse_events(net: NetworkSpec, counts: np.ndarray) -> float:
    """Spike events at the plastic synapses in one cycle, from its spike counts per population.

    A sensory spike is one event at each of the 2 N_a plastic synapses it is pre of (delivery and
    pre-side STDP update); an action spike one at each of the 2 N_s it is post of (post-side
    update).
    """
    n_s, n_a = net.populations.sensory, net.populations.action
    return float((counts[0] + counts[1]) * 2 * n_a + (counts[2] + counts[3]) * 2 * n_s)


def fill_sizes(row: dict, net: NetworkSpec) -> None:
    """Neurons, plastic synapses and Poisson sources of the row's ``dof`` joints."""
    neurons, synapses = network_sizes(net)
    dof = row["dof"]
    row.update(neurons=neurons * dof, plastic_synapses=synapses * dof,
               poisson_sources=poisson_sources(net) * dof)


def fill_times(row: dict, net: NetworkSpec, secs, snn_s, counts, run_s=(), cpu_s=()) -> None:
    """The time and event columns from the kept cycles' wall seconds, spike counts, simulator
    call seconds (``run_s``) and the network step's process CPU seconds (``cpu_s``)."""
    secs = np.asarray(secs, dtype=float)
    cpu_s = np.asarray(cpu_s, dtype=float)
    if cpu_s.size == secs.size and np.isfinite(cpu_s).all():
        row["cpu_sec_per_cycle"] = float(np.median(cpu_s))
        row["cpu_min_s"] = float(cpu_s.min())  # the fastest cycle, as the floor is timed
    sec = float(np.median(secs))
    edge = max(1, int(round(EDGE_SHARE * len(secs))))
    run_s = np.asarray(run_s, dtype=float)
    row.update(start_sec_per_cycle=float(np.median(secs[:edge])),
               end_sec_per_cycle=float(np.median(secs[-edge:])))
    if run_s.size == secs.size and np.isfinite(run_s).all():
        over = secs / run_s
        row.update(run_sec_per_cycle=float(np.median(run_s)),
                   start_over_run=float(np.median(over[:edge])),
                   end_over_run=float(np.median(over[-edge:])))
    mean_counts = np.mean(np.asarray(counts, dtype=float), axis=0)
    row.update(
        n_cycles=len(secs), sec_per_cycle=sec, p10_s=float(np.percentile(secs, 10)),
        p90_s=float(np.percentile(secs, 90)), rtf=net.step_ms / 1000.0 / sec,
        min_s=float(secs.min()), rtf_best=net.step_ms / 1000.0 / float(secs.min()),
        snn_sec_per_cycle=float(np.median(snn_s)), spikes_per_cycle=float(mean_counts.sum()),
        sensory_spikes=float(mean_counts[0:2].sum()), action_spikes=float(mean_counts[2:4].sum()),
        reward_spikes=float(mean_counts[4:6].sum()),
        neuron_updates_per_s=row["neurons"] * net.substeps_per_step / sec,
        synapse_events_per_s=synapse_events(net, mean_counts) / sec,
    )
    fill_limits(row, net)


def fill_limits(row: dict, net: NetworkSpec) -> None:
    """Work per joint-cycle and the CPU cycles it took per item (needs ``engine_threads`` and
    ``cpu_mhz``; NaN where the clock is unknown).

    Neuron updates: every neuron (subtract block included) at every 0.1 ms step. Random draws:
    every Poisson source at every step (sources x steps). Synapse events: as
    :func:`synapse_events`. Core cycles: median wall seconds x clock x the threads the engine ran,
    per joint; ``cycles_per_*`` divide all of them by one kind of item (an all-in figure).
    ``cpu_cycles_per_joint_cycle``: the same from the network step's process CPU seconds (all
    threads), which other work on the machine inflates less than wall seconds.
    """
    dof, steps, sec = row["dof"], net.substeps_per_step, row["sec_per_cycle"]
    nu = row["neurons"] * steps / dof
    draws = row["poisson_sources"] * steps / dof
    events = row["synapse_events_per_s"] * sec / dof
    row.update(sec_per_joint_cycle=sec / dof, neuron_updates_per_joint_cycle=nu,
               random_draws_per_joint_cycle=draws, synapse_events_per_joint_cycle=events)
    mhz, threads = row["cpu_mhz"], row["engine_threads"]
    cycles = sec * mhz * 1e6 * threads / dof if _finite(mhz) and _finite(threads) else math.nan
    row.update(core_cycles_per_joint_cycle=cycles, cycles_per_neuron_update=cycles / nu,
               cycles_per_random_draw=cycles / draws,
               cycles_per_synapse_event=cycles / events if events > 0 else math.nan)
    cpu_s = row["cpu_sec_per_cycle"]
    row["cpu_cycles_per_joint_cycle"] = (cpu_s * mhz * 1e6 / dof if _finite(mhz) and _finite(cpu_s)
                                         else math.nan)


def fill_breakdown(row: dict, best_s: dict[str, float]) -> None:
    """Phase shares of the row's cycle from the fastest cycle (CPU seconds of the process) of each
    switched-off variant, and the CPU cycles per item of each phase at the row's clock.

    ``best_s``: ``full`` (everything on), ``frozen`` (learning off: no weight integration), and
    with learning off too ``undriven`` (every source drawn, all with weight 0: no input spikes,
    hence almost no synapse work) and ``silent`` (every source rate 0: nothing drawn). Shares of
    ``full``: neurons and fixed work = silent; sources = undriven - silent; delivery (spikes,
    traces, winner-take-all, reward) = frozen - undriven; plasticity = full - frozen. Not
    clipped: a share within noise of 0 may come out slightly negative. CPU seconds, unlike wall
    seconds, do not grow when other work on the machine takes the core.
    """
    full = best_s["full"]
    row.update(breakdown_cpu_s=full, t_neurons_frac=best_s["silent"] / full,
               t_sources_frac=(best_s["undriven"] - best_s["silent"]) / full,
               t_delivery_frac=(best_s["frozen"] - best_s["undriven"]) / full,
               t_plasticity_frac=(full - best_s["frozen"]) / full)
    mhz = row["cpu_mhz"]
    cycles = full * mhz * 1e6 / row["dof"] if _finite(mhz) else math.nan  # per joint-cycle
    events = row["synapse_events_per_joint_cycle"]
    row.update(
        neuron_phase_cycles_per_update=row["t_neurons_frac"] * cycles
        / row["neuron_updates_per_joint_cycle"],
        source_phase_cycles_per_draw=row["t_sources_frac"] * cycles
        / row["random_draws_per_joint_cycle"],
        synapse_phase_cycles_per_event=(row["t_delivery_frac"] + row["t_plasticity_frac"]) * cycles
        / events if events > 0 else math.nan)


def _finite(value) -> bool:
    return value is not None and isinstance(value, int | float) and math.isfinite(value)

"""``dreach bench-realtime``: seconds per 150 ms cycle against DoF, numba and NEST side by side."""

from __future__ import annotations

import gc
import inspect
import math
import os
import re
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .exceptions import DreachError
from .reward import compute_reward
from .spec import CHAIN_MAX_DOF, NETWORK_PRESETS, UR5_DOF, MetricsSpec, NetworkSpec, RobotSpec

BACKENDS = ("numba", "nest")
LOOPS = ("snn", "full")
PAPER_REALTIME_DOF = 13  # paper section IV-C / Fig. 10: NEST 2 on a 2014 desktop
NEST_BASELINE_REALTIME_DOF = {1: 4, 2: 6}  # research/nest-baseline.md, NEST 3.10 on this machine
# nest-baseline.md: wall seconds per 150 ms step of a throw-away NEST 3.10 model (1 / 2 threads).
NEST_BASELINE_SEC = {
    1: {1: 0.0275, 2: 0.0561, 4: 0.133, 6: 0.208, 8: 0.304, 13: 0.585, 16: 0.765, 32: 2.57,
        64: 8.59},
    2: {1: 0.0193, 2: 0.0356, 4: 0.0703, 6: 0.142, 8: 0.219, 13: 0.365, 16: 0.461, 32: 1.51},
}
SUBTRACT_NEURONS = 9  # the STICK subtract block of one joint
ROW_FIELDS = [
    "order", "dof", "backend", "threads", "loop", "status", "note", "n_cycles", "build_s",
    "sec_per_cycle", "p10_s", "p90_s", "rtf", "min_s", "rtf_best", "snn_sec_per_cycle",
    "neurons", "plastic_synapses",
    "spikes_per_cycle", "sensory_spikes", "action_spikes", "reward_spikes",
    "neuron_updates_per_s", "synapse_events_per_s", "peak_rss_mb", "rss_added_mb", "load_1min",
    "run_sec_per_cycle", "start_sec_per_cycle", "end_sec_per_cycle", "start_over_run",
    "end_over_run",
]
# start_/end_sec_per_cycle: median over the first / last EDGE_SHARE of the timed cycles (a flat
# cost per cycle gives equal figures); run_sec_per_cycle: the engine's own simulation call alone
# (nest.Run on the NEST backend, which reports it as ``last_run_s``), median per cycle;
# start_/end_over_run: median of (cycle / that call) over the same first / last cycles, a figure
# that other load on the machine moves much less than the seconds.
EDGE_SHARE = 0.1


class BackendMissing(Exception):
    """A simulator backend that cannot be imported here (reported as status ``missing``)."""


@dataclass(frozen=True)
class BenchConfig:
    """What one ``bench-realtime`` run measures."""

    dofs: tuple[int, ...] = (1, 2, 4, 6, 8, 13, 16, 32, 64, 128, 256, 512, 1024, 2048, 4096)
    backends: tuple[str, ...] = BACKENDS
    threads: tuple[int, ...] = (1, 2)
    loops: tuple[str, ...] = ("snn",)
    cycles: int = 20
    warmup: int = 3
    max_cycle_s: float = 2.0
    max_build_s: float = 120.0
    seed: int = 0
    preset: str = "paper"

    def check(self) -> BenchConfig:
        """Raise DreachError naming the option when a value is out of range."""
        bad = [d for d in self.dofs if not 1 <= d <= CHAIN_MAX_DOF]
        if not self.dofs or bad:
            raise DreachError(f"bench-realtime: --dof: values must be 1-{CHAIN_MAX_DOF}, got {bad}")
        for name, values, allowed in (("--backend", self.backends, BACKENDS),
                                      ("--loop", self.loops, LOOPS)):
            unknown = [v for v in values if v not in allowed]
            if not values or unknown:
                raise DreachError(
                    f"bench-realtime: {name}: unknown {unknown}; allowed: {', '.join(allowed)}"
                )
        import os

        import numba

        top = min(os.cpu_count() or 1, numba.config.NUMBA_NUM_THREADS)
        if not self.threads or min(self.threads) < 1 or max(self.threads) > top:
            raise DreachError(
                f"bench-realtime: --threads: values must be 1-{top} (cores here), got {list(self.threads)}")
        if not 1 <= self.cycles <= 100_000 or not 0 <= self.warmup <= 100_000:
            raise DreachError(f"bench-realtime: --cycles must be 1-100000 and --warmup 0-100000, got "
                              f"{self.cycles} and {self.warmup}")
        if self.preset not in NETWORK_PRESETS:
            raise DreachError(f"bench-realtime: --preset: unknown {self.preset!r}; allowed: "
                              f"{', '.join(NETWORK_PRESETS)}")
        if not self.max_cycle_s > 0 or not self.max_build_s > 0:
            raise DreachError("bench-realtime: --max-cycle-s and --max-build-s must be > 0")
        return self


def parse_list(text: str, option: str, kind: type = str) -> tuple:
    """``"1,2,4"`` -> ``(1, 2, 4)``; raises DreachError naming ``option`` on a bad item."""
    items = [t.strip() for t in text.split(",") if t.strip()]
    try:
        return tuple(kind(t) for t in items)
    except ValueError:
        raise DreachError(f"bench-realtime: {option}: expected a comma list of {kind.__name__}, "
                          f"got {text!r}") from None


def plan(config: BenchConfig) -> list[tuple[int, str, int, str]]:
    """The run order (dof, loop, threads, backend): backends innermost, alternating A B A B."""
    return [(d, lp, t, b) for d in config.dofs for lp in config.loops for t in config.threads
            for b in config.backends]


def load_engine(backend: str) -> type:
    """The engine class of ``backend``; raises BackendMissing when it cannot be imported."""
    try:
        if backend == "nest":
            import nest  # noqa: F401  (the backend imports it lazily, at build time)

            from .snn.nest_backend import NestJointNetworks as engine
        else:
            from .snn.network import JointNetworks as engine
    except ImportError as exc:  # the simulator (or the engine module) is not installed
        raise BackendMissing(f"{backend}: {exc}") from None
    return engine


# ------------------------------------------------------------------------------ measurement
def _rss_hwm_reset() -> None:
    """Reset the kernel's RSS high-water mark of this process (Linux >= 4.0), if allowed."""
    try:
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
    except OSError:
        pass


def _proc_kib(path: str, field: str) -> float | None:
    """A ``field: N kB`` line of a /proc file in KiB (None where unavailable)."""
    try:
        with open(path) as handle:
            return float(re.search(rf"{field}:\s+(\d+)", handle.read()).group(1))
    except (OSError, AttributeError):
        return None


def _rss_mb() -> float:
    """This process's resident memory now (VmRSS) in MiB (NaN where unavailable)."""
    kib = _proc_kib("/proc/self/status", "VmRSS")
    return math.nan if kib is None else kib / 1024.0


def _rss_hwm_mb() -> float:
    """This process's RSS high-water mark (VmHWM) in MiB; ru_maxrss where /proc is absent."""
    try:
        with open("/proc/self/status") as handle:
            return int(re.search(r"VmHWM:\s+(\d+)", handle.read()).group(1)) / 1024.0
    except (OSError, AttributeError):
        import resource

        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def robot_for(dof: int) -> RobotSpec:
    """The UR5 up to 6 driven joints, a generated chain beyond."""
    return RobotSpec(kind="ur5", dof=dof) if dof <= UR5_DOF else RobotSpec(kind="chain", dof=dof)


def network_sizes(net: NetworkSpec) -> tuple[int, int]:
    """(neurons, plastic synapses) of one joint: 2 sensory, 2 action, 2 reward populations and
    the subtract block; sensory -> action all-to-all plastic."""
    p = net.populations
    n_sensory, n_action = 2 * p.sensory, 2 * p.action
    return n_sensory + n_action + 2 * p.reward + SUBTRACT_NEURONS, n_sensory * n_action


def _set_threads(backend: str, engine: type, threads: int) -> dict:
    """Thread setting for one build: numba in-process (``set_num_threads``); otherwise the
    engine's ``threads`` keyword (NEST: ``local_num_threads``). Returns constructor keywords."""
    if backend == "numba":
        import numba

        if threads > numba.config.NUMBA_NUM_THREADS:
            raise DreachError(
                f"bench-realtime: --threads: numba has {numba.config.NUMBA_NUM_THREADS} threads "
                f"here, got {threads} (set NUMBA_NUM_THREADS)"
            )
        numba.set_num_threads(threads)
        return {}
    try:
        params = inspect.signature(engine).parameters
    except (TypeError, ValueError):
        params = {}
    return {"threads": threads} if "threads" in params else {}


def _parallel_min_networks(engine: type) -> int:
    """Fewest networks the engine runs in parallel (its module's ``PARALLEL_MIN_NETWORKS``)."""
    return int(getattr(sys.modules.get(engine.__module__), "PARALLEL_MIN_NETWORKS", 1))


def _engine_threads(backend: str, networks, requested: int, n_networks: int) -> int:
    """Threads the built engine really uses: NEST's kernel status; numba's serial kernel below
    ``PARALLEL_MIN_NETWORKS``."""
    if not type(networks).__module__.startswith("dreach.snn"):
        return requested
    if backend == "nest":
        import nest

        return int(nest.GetKernelStatus("local_num_threads"))
    return 1 if n_networks < _parallel_min_networks(type(networks)) else requested


def _targets_deg(rng: np.random.Generator, n_full: int) -> np.ndarray:
    return rng.uniform(-90.0, 90.0, size=n_full)


def _pop_counts(networks, res) -> np.ndarray:
    """(8,) spikes per population of the last cycle, summed over joints (engine's
    ``population_counts`` order: smaller, greater, up, down, reward_up, reward_down, output+,
    output-); only up and down when the engine cannot tell."""
    if hasattr(networks, "population_counts"):
        return np.asarray(networks.population_counts(), dtype=float).reshape(-1, 8).sum(axis=0)
    out = np.zeros(8)
    out[2], out[3] = np.sum(res.s_up), np.sum(res.s_down)
    return out


def synapse_events(net: NetworkSpec, counts: np.ndarray) -> float:
    """Spike events at the plastic synapses in one cycle, from its spike counts per population.

    A sensory spike is one event at each of the 2 N_a plastic synapses it is pre of (delivery and
    pre-side STDP update); an action spike one at each of the 2 N_s it is post of (post-side
    update). The same count as ``dreach bench-engine`` (:mod:`dreach.snn.bench`).
    """
    n_s, n_a = net.populations.sensory, net.populations.action
    return float((counts[0] + counts[1]) * 2 * n_a + (counts[2] + counts[3]) * 2 * n_s)


class _Samples:
    """Per-cycle wall seconds (whole cycle, network part) and spike counts, with the bound rule.

    Up to and including the first timed cycle, the row stops when two consecutive cycles took
    longer than ``bound_s`` (one noisy cycle on a shared machine does not end a series), when one
    cycle took longer than 10 x ``bound_s``, or, without warm-up, when the first cycle is over.
    """

    def __init__(self, warmup: int, bound_s: float) -> None:
        self.warmup, self.bound_s = warmup, bound_s
        self.secs: list[float] = []
        self.snn_s: list[float] = []
        self.run_s: list[float] = []
        self.counts: list[np.ndarray] = []

    def over(self) -> bool:
        """Whether the last cycle ends the row."""
        n, secs, bound = len(self.secs), self.secs, self.bound_s
        if n == 0 or n > self.warmup + 1:
            return False
        if secs[-1] > 10.0 * bound or (n == 1 and self.warmup == 0 and secs[-1] > bound):
            return True
        return n >= 2 and secs[-1] > bound and secs[-2] > bound


class _TimedController:
    """Wraps the real SNNController: times its step and reads the spike counts (untimed)."""

    name = "snn"

    def __init__(self, inner, samples: _Samples) -> None:
        self.inner, self.samples = inner, samples
        self.t_first: float | None = None
        self.untimed_s = 0.0

    def step(self, *args):
        t0 = time.perf_counter()
        if self.t_first is None:
            self.t_first = t0
        out = self.inner.step(*args)
        t1 = time.perf_counter()
        self.samples.snn_s.append(t1 - t0)
        self.samples.run_s.append(getattr(self.inner.networks, "last_run_s", math.nan))
        self.samples.counts.append(_pop_counts(self.inner.networks, out))
        self.untimed_s = time.perf_counter() - t1
        return out


class _OverBound(Exception):
    """Raised from the loop callback to stop a cycle that ran over the bound."""


def _time_snn(networks, arm, dof: int, n_cycles: int, samples: _Samples, rng) -> None:
    """Time ``networks.step`` alone; arm and ``towards`` reward run between steps, untimed."""
    q = arm.reset()
    target_full = _targets_deg(rng, arm.n_joints)
    q[dof:] = target_full[dof:]
    arm.set_joint_angles_deg(q)
    q = arm.joint_angles_deg()
    target = target_full[None, :dof]
    prev = np.abs(q[None, :dof] - target)
    r_up = np.zeros((1, dof))
    r_down = np.zeros((1, dof))
    plastic = np.ones(1, dtype=bool)
    for _ in range(n_cycles):
        t0 = time.perf_counter()
        res = networks.step(q[None, :dof], target, r_up, r_down, plastic)
        dt = time.perf_counter() - t0
        samples.secs.append(dt)
        samples.snn_s.append(dt)
        samples.run_s.append(getattr(networks, "last_run_s", math.nan))
        samples.counts.append(_pop_counts(networks, res))
        if samples.over():
            return
        cmd = q.copy()
        cmd[:dof] += np.asarray(res.delta_deg)[0]
        q = arm.command(cmd)
        dist = np.abs(q[None, :dof] - target)
        r = compute_reward("towards", prev, dist, res.s_up, res.s_down)
        r_up, r_down, prev = r.reward_up, r.reward_down, dist


def _time_full(networks, arm, dof: int, n_cycles: int, samples: _Samples, rng) -> None:
    """Time whole cycles of the runner's closed loop (encode, network, decode, arm, reward, log)."""
    from .results import StepLog
    from .runner import Phase, SNNController, TargetSet, closed_loop

    q_t = _targets_deg(rng, arm.n_joints)
    pos, quat = arm.fk_deg(q_t)
    targets = TargetSet(np.zeros(1, dtype=np.int64), q_t[None], pos[None], quat[None])
    ctrl = _TimedController(SNNController(networks), samples)
    last: list[float] = []

    def on_step(_n_done: int, _step: int) -> None:
        now = time.perf_counter()
        start = last[0] if last else ctrl.t_first
        samples.secs.append(now - start - ctrl.untimed_s)  # minus reading the spike counts
        last[:] = [now]
        if samples.over():
            raise _OverBound

    # targets never finish within the run: hold and timeout beyond it
    metrics = MetricsSpec(timeout_steps=n_cycles + 2, hold_steps=n_cycles + 2)
    try:
        phases = [Phase("bench", "towards", "towards", steps=n_cycles)]
        closed_loop(ctrl, [arm], dof, targets, phases, metrics, [0], StepLog(), on_step=on_step)
    except _OverBound:
        pass


def bench_one(engine: type, backend: str, dof: int, threads: int, loop: str,
              config: BenchConfig) -> dict:
    """Build one DoF's networks on ``backend`` and time warm-up + timed cycles (batch 1)."""
    from .arm.env import Arm

    net = NetworkSpec(backend=backend, preset=config.preset)
    neurons, synapses = network_sizes(net)
    row = _empty_row(dof, backend, threads, loop)
    row.update(neurons=neurons * dof, plastic_synapses=synapses * dof)
    kwargs = _set_threads(backend, engine, threads)
    gc.collect()
    rss_before = _rss_mb()
    _rss_hwm_reset()
    t0 = time.perf_counter()
    networks = engine(net, 1, dof, [config.seed], **kwargs)
    row["build_s"] = time.perf_counter() - t0
    actual = _engine_threads(backend, networks, threads, dof)
    notes = [] if actual == threads else [f"engine ran {actual} thread(s) at this size"]
    arm = Arm(robot_for(dof), step_ms=net.step_ms)
    samples = _Samples(config.warmup, config.max_cycle_s)
    timer = _time_full if loop == "full" else _time_snn
    try:
        timer(networks, arm, dof, config.warmup + config.cycles, samples,
              np.random.default_rng(config.seed))
    finally:
        arm.close()
        if hasattr(networks, "close"):
            networks.close()
    row["peak_rss_mb"] = _rss_hwm_mb()
    row["rss_added_mb"] = row["peak_rss_mb"] - rss_before  # what this row's build and run added
    row["load_1min"] = os.getloadavg()[0]  # other work on the 2 cores skews the figures
    n = len(samples.secs)
    over = samples.over()
    if over:  # stopped: the figures are those of the cycle that ran over
        kept = slice(n - 1, n)
        kind = f"warm-up cycle {n}" if n <= config.warmup else "the first timed cycle"
        notes.append(f"stopped at {kind}: {samples.secs[-1]:.3g} s > bound "
                     f"{config.max_cycle_s:g} s")
    else:
        kept = slice(config.warmup, n)
    _fill_times(row, net, samples.secs[kept], samples.snn_s[kept], samples.counts[kept],
                samples.run_s[kept])
    row["status"] = "over_bound" if over else "ok"
    row["note"] = "; ".join(notes)
    del networks
    gc.collect()
    return row


def _empty_row(dof: int, backend: str, threads: int, loop: str) -> dict:
    row = dict.fromkeys(ROW_FIELDS, math.nan)
    row.update(dof=dof, backend=backend, threads=threads, loop=loop, status="", note="", n_cycles=0)
    return row


def _fill_times(row: dict, net: NetworkSpec, secs, snn_s, counts, run_s=()) -> None:
    secs = np.asarray(secs, dtype=float)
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


def run_bench(config: BenchConfig, loader: Callable[[str], type] = load_engine,
              on_row: Callable[[dict], None] | None = None) -> dict:
    """Every (dof, loop, threads, backend) of ``config`` in interleaved order: ``{rows, summary}``.

    A backend that cannot be loaded gives ``missing`` rows. Once a (backend, threads, loop) series
    runs over ``max_cycle_s`` (or over ``max_build_s`` to build), or its next DoF is predicted to
    (:func:`_predicted_over`), its larger DoF are not built and are reported ``over_bound``. A row
    that raises is reported ``error`` (with the message) and ends its series; Ctrl-C ends the run
    with the rows measured so far (``summary["interrupted"]``).
    """
    config.check()
    load_before = os.getloadavg()
    engines: dict[str, type | str | tuple] = {}  # class, missing reason, or ("error", message)
    for backend in config.backends:
        try:
            engines[backend] = loader(backend)
        except BackendMissing as exc:
            engines[backend] = str(exc)
    jit_s = _warm_engines(engines, config)  # a backend that fails here gets 'error' rows
    stopped: dict[tuple, tuple[str, str]] = {}  # series -> (status, why its larger DoF do not run)
    last_row: dict[tuple, dict] = {}  # series -> its last measured row (for the predictions)
    rows: list[dict] = []
    interrupted = False
    for dof, loop, threads, backend in plan(config):
        key = (backend, threads, loop)
        engine = engines[backend]
        row = _empty_row(dof, backend, threads, loop)
        skip = _predicted_over(last_row.get(key), dof, config)
        if isinstance(engine, str):
            row.update(status="missing", note=engine)
        elif isinstance(engine, tuple):
            row.update(status=engine[0], note=engine[1])
        elif key in stopped:
            row.update(status=stopped[key][0], note=f"not run: {stopped[key][1]}")
        elif skip is not None:
            row.update(status="over_bound", note=f"not built: {skip}")
            stopped[key] = ("over_bound", f"dof {dof} predicted over a bound")
        else:
            try:
                row = bench_one(engine, backend, dof, threads, loop, config)
            except KeyboardInterrupt:
                interrupted = True
                break
            except Exception as exc:  # one failing row must not lose the others
                row.update(status="error", note=f"{type(exc).__name__}: {exc}"[:300])
                stopped[key] = ("error", f"dof {dof} failed")
            else:
                last_row[key] = row
                if row["status"] == "over_bound":
                    stopped[key] = ("over_bound", f"dof {dof} already over the cycle bound")
                elif row["build_s"] > config.max_build_s:
                    stopped[key] = ("over_bound", f"dof {dof} took {row['build_s']:.0f} s to build")
        row["order"] = len(rows)
        rows.append(row)
        if on_row is not None:
            on_row(row)
    _restore_numba_threads()
    summary = summarize(rows)
    summary["jit_warmup_s"] = jit_s
    summary["interrupted"] = interrupted
    # other work on the machine skews the figures: keep the 1-minute load average around the run
    summary["load_avg_1min"] = {"before": load_before[0], "after": os.getloadavg()[0]}
    summary["config"] = {k: list(v) if isinstance(v, tuple) else v
                         for k, v in config.__dict__.items()}
    return {"rows": rows, "summary": summary}


def _predicted_over(last: dict | None, dof: int, config: BenchConfig) -> str | None:
    """Why ``dof`` should not be built, scaling the series' last row linearly in DoF (a lower
    bound for NEST, whose cost per joint grows): build time over ``max_build_s``, one cycle over
    10 x ``max_cycle_s``, or memory over 80 % of what the machine has available."""
    if last is None:
        return None
    scale = dof / last["dof"]
    build_s, cycle_s = last["build_s"] * scale, last["sec_per_cycle"] * scale
    if build_s > config.max_build_s:
        return f"predicted build {build_s:.0f} s > {config.max_build_s:g} s"
    if cycle_s > 10.0 * config.max_cycle_s:
        return f"predicted cycle {cycle_s:.0f} s > 10 x {config.max_cycle_s:g} s"
    avail_kib = _proc_kib("/proc/meminfo", "MemAvailable")
    mem_mb = max(last["rss_added_mb"], 0.0) * scale
    if avail_kib is not None and mem_mb > 0.8 * avail_kib / 1024.0:
        return f"predicted memory {mem_mb:.0f} MiB > 80 % of {avail_kib / 1024.0:.0f} MiB available"
    return None


def _warm_engines(engines: dict, config: BenchConfig) -> float:
    """Compile (numba) / load (NEST) each engine once so no row pays for it: 1 DoF, and for numba
    also the size its parallel kernel starts at, with each thread count. An engine that fails
    is replaced in ``engines`` by ``("error", message)``."""
    t0 = time.perf_counter()
    for backend, engine in list(engines.items()):
        if not isinstance(engine, type):
            continue
        sizes = {1, _parallel_min_networks(engine)} if backend == "numba" else {1}
        try:
            for threads in config.threads if backend == "numba" else (1,):
                for dof in sorted(sizes):
                    net = NetworkSpec(backend=backend, preset=config.preset)
                    networks = engine(net, 1, dof, [config.seed],
                                      **_set_threads(backend, engine, threads))
                    z = np.zeros((1, dof))
                    for _ in range(2):
                        networks.step(z, z + 10.0, z + 1.0, z, np.ones(1, dtype=bool))
                    if hasattr(networks, "close"):
                        networks.close()
                    del networks
        except Exception as exc:  # reported in every row of the backend
            engines[backend] = ("error", f"warm-up failed: {type(exc).__name__}: {exc}"[:300])
    return time.perf_counter() - t0


def _restore_numba_threads() -> None:
    import numba

    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)


# ---------------------------------------------------------------------------------- summary
def _fit(dofs: Sequence[float], secs: Sequence[float]) -> dict | None:
    """Least-squares sec_per_cycle = intercept + slope * dof, and its R^2."""
    if len(dofs) < 3:
        return None
    x, y = np.asarray(dofs, float), np.asarray(secs, float)
    slope, intercept = np.polyfit(x, y, 1)
    resid = y - (intercept + slope * x)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(np.sum(resid**2)) / ss_tot if ss_tot > 0 else 1.0
    return {"s_per_joint_cycle": float(slope), "intercept_s": float(intercept), "r2": r2,
            "points": len(x)}


def series_name(backend: str, threads: int, loop: str) -> str:
    """Label of one line of the figure, e.g. ``numba/1t/snn``."""
    return f"{backend}/{threads}t/{loop}"


def summarize(rows: list[dict]) -> dict:
    """Largest real-time DoF and cost slope per series, numba/NEST ratio per DoF, the goals."""
    ok = [r for r in rows if r["status"] == "ok"]
    series: dict[str, dict] = {}
    for r in rows:
        name = series_name(r["backend"], r["threads"], r["loop"])
        s = series.setdefault(name, {"largest_realtime_dof": None, "fit": None, "status": set(),
                                     "largest_realtime_dof_best": None})
        s["status"].add(r["status"])
    for name, s in series.items():
        mine = sorted((r for r in ok if series_name(r["backend"], r["threads"], r["loop"]) == name),
                      key=lambda r: r["dof"])
        rt = [r["dof"] for r in mine if r["rtf"] >= 1.0]
        s["largest_realtime_dof"] = max(rt) if rt else None
        best = [r["dof"] for r in mine if r["rtf_best"] >= 1.0]  # fastest cycle: load-robust
        s["largest_realtime_dof_best"] = max(best) if best else None
        s["fit"] = _fit([r["dof"] for r in mine], [r["sec_per_cycle"] for r in mine])
        s["status"] = sorted(s["status"])
    ratios = []
    by_key = {(r["dof"], r["threads"], r["loop"], r["backend"]): r for r in ok}
    for (dof, threads, loop, backend), r in sorted(by_key.items()):
        other = by_key.get((dof, threads, loop, "nest"))
        if backend == "numba" and other is not None:
            ratios.append({"dof": dof, "threads": threads, "loop": loop,
                           "nest_over_numba": other["sec_per_cycle"] / r["sec_per_cycle"]})
    return {"series": series, "speed_ratio": ratios, "goals": _goals(rows, series, ratios),
            "paper_realtime_dof": PAPER_REALTIME_DOF,
            "nest_baseline_realtime_dof": {str(k): v
                                           for k, v in NEST_BASELINE_REALTIME_DOF.items()}}


def _goals(rows: list[dict], series: dict, ratios: list[dict]) -> list[dict]:
    """Issue 5 section 2, measured where this run has the rows (None: not measured)."""
    ok = [r for r in rows if r["status"] == "ok"]

    def find(dof, backend, threads, loop):
        return next((r for r in ok if (r["dof"], r["backend"], r["threads"], r["loop"])
                     == (dof, backend, threads, loop)), None)

    goals = []
    r13 = find(13, "numba", 1, "snn")
    goals.append(("numba snn, 1 thread: 13 DoF at >= 100x real time (rtf)",
                  r13 and r13["rtf"], ">=", 100.0))
    numba_snn = [s for n, s in series.items() if n.startswith("numba/") and n.endswith("/snn")]
    best = max((s["largest_realtime_dof"] or 0 for s in numba_snn), default=0)
    # decided only by a real-time row at >= 1000 DoF or a too-slow row at <= 1000 DoF
    slow = any(r["backend"] == "numba" and r["loop"] == "snn" and r["dof"] <= 1000
               and (r["rtf"] < 1.0 or r["status"] == "over_bound") for r in rows)
    goals.append(("largest real-time DoF, numba snn, any thread count",
                  best if best >= 1000 or slow else None, ">=", 1000.0))
    ratio13 = [x["nest_over_numba"] for x in ratios if x["dof"] == 13 and x["loop"] == "snn"]
    goals.append(("NEST/numba seconds per cycle at 13 DoF, same run (min over threads)",
                  min(ratio13) if ratio13 else None, ">=", 100.0))
    pairs = [(find(6, "numba", t, "full"), find(6, "numba", t, "snn")) for t in (1, 2)]
    fr = [f["sec_per_cycle"] / s["sec_per_cycle"] for f, s in pairs if f and s]
    goals.append(("full/snn seconds per cycle at 6 DoF, numba (max over threads)",
                  max(fr) if fr else None, "<=", 2.0))
    r2 = [s["fit"]["r2"] for n, s in series.items() if n.startswith("numba/") and s["fit"]]
    goals.append(("cost linear in DoF: R^2 of the fit, numba (min over series)",
                  min(r2) if r2 else None, ">=", 0.98))
    out = []
    for text, value, op, need in goals:
        passed = None if value is None else bool(value >= need if op == ">=" else value <= need)
        out.append({"goal": text, "measured": value, "need": f"{op} {need:g}", "passed": passed})
    return out


# ----------------------------------------------------------------------------------- output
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

    ``owned``: the :class:`~dreach.io.OutputDir` from :func:`claim_out_dir` (files registered
    in its manifest before they are written)."""
    import csv

    from .io import (
        atomic_open,
        ensure_writable_dir,
        package_versions,
        write_json_atomic,
        write_text_atomic,
    )

    out_dir = ensure_writable_dir(Path(out_dir))
    if owned is not None:
        for name in OUTPUT_FILES:
            owned.path(name)
    csv_path, json_path = out_dir / "bench.csv", out_dir / "bench.json"
    png_path = out_dir / "bench.png"
    with atomic_open(csv_path) as handle:
        writer = csv.DictWriter(handle, fieldnames=ROW_FIELDS, lineterminator="\n")
        writer.writeheader()
        for row in result["rows"]:
            writer.writerow({k: _csv_cell(row[k]) for k in ROW_FIELDS})
    meta = jsonable(result)
    meta["versions"] = package_versions("numpy", "numba", "nest-simulator", "pybullet")
    write_json_atomic(json_path, meta)
    plot_rtf(result["rows"], png_path)
    md_path = out_dir / "bench.md"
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


def plot_rtf(rows: list[dict], path: Path) -> None:
    """Real-time factor against DoF, log-log, one line per series; rtf = 1 and the paper marked."""
    import tempfile

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.5, 4.8))
    names = sorted({series_name(r["backend"], r["threads"], r["loop"]) for r in rows})
    for i, name in enumerate(names):
        mine = sorted((r for r in rows if series_name(r["backend"], r["threads"], r["loop"]) == name
                       and r["status"] in ("ok", "over_bound") and not math.isnan(r["rtf"])),
                      key=lambda r: r["dof"])
        if not mine:  # nothing measured: say why in the legend
            status = sorted({r["status"] for r in rows
                             if series_name(r["backend"], r["threads"], r["loop"]) == name})
            ax.plot([], [], " ", label=f"{name}: {', '.join(status)} (no figure)")
            continue
        color = f"C{i}"
        style = "-" if name.startswith("numba") else "--"
        ok = [r for r in mine if r["status"] == "ok"]
        ax.plot([r["dof"] for r in mine], [r["rtf"] for r in mine], style, color=color, label=name)
        ax.plot([r["dof"] for r in ok], [r["rtf"] for r in ok], "o", color=color, ms=4)
        over = [r for r in mine if r["status"] == "over_bound"]
        ax.plot([r["dof"] for r in over], [r["rtf"] for r in over], "x", color=color, ms=7)
    for threads, table in NEST_BASELINE_SEC.items():
        ax.plot(list(table), [0.15 / s for s in table.values()], ":" if threads == 1 else "-.",
                color="grey", lw=1, label=f"NEST 3.10 baseline, {threads}t (nest-baseline.md)")
    ax.axhline(1.0, color="k", lw=1)
    ax.text(0.99, 1.08, "real time (rtf = 1)", fontsize=8, ha="right",
            transform=ax.get_yaxis_transform())
    ax.axvline(PAPER_REALTIME_DOF, color="r", lw=0.8, ls="-.")
    ax.text(PAPER_REALTIME_DOF * 1.05, 0.02, "paper: 13 DoF", color="r", fontsize=8)
    ax.set_xscale("log", base=2)
    ax.set_yscale("log")
    dofs = sorted({r["dof"] for r in rows if r["dof"] & (r["dof"] - 1) == 0})  # powers of 2
    ax.set_xticks(dofs, [str(d) for d in dofs], fontsize=7)
    ax.set_xlabel("degrees of freedom (one network per joint)")
    ax.set_ylabel("real-time factor (150 ms / wall s per cycle)")
    ax.set_title("Real-time factor against DoF (cf. paper Fig. 10); x: stopped over the bound")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".png", dir=path.parent)
    os.close(fd)
    try:
        fig.savefig(tmp, dpi=110, bbox_inches="tight", format="png")
        os.replace(tmp, path)
    finally:
        plt.close(fig)
        if os.path.exists(tmp):
            os.unlink(tmp)


def _fmt(value, spec: str) -> str:
    value = _clean(value)
    return "-" if value is None else format(value, spec)


def format_row(row: dict) -> str:
    """One line of the table."""
    return (f"{row['dof']:>5} {row['backend']:<6} {row['threads']:>2}t {row['loop']:<4} "
            f"{row['status']:<10} build {_fmt(row['build_s'], '8.3f')} s  "
            f"{_fmt(row['sec_per_cycle'], '10.3e')} s/cycle "
            f"[{_fmt(row['p10_s'], '.2e')}, {_fmt(row['p90_s'], '.2e')}]  "
            f"rtf {_fmt(row['rtf'], '9.3g')}  {_fmt(row['neuron_updates_per_s'], '.3g')} nu/s  "
            f"{_fmt(row['synapse_events_per_s'], '.3g')} se/s  "
            f"{_fmt(row['peak_rss_mb'], '.0f')} MiB  load {_fmt(row['load_1min'], '.1f')}"
            + (f"  first/last {EDGE_SHARE:.0%} {_fmt(row['start_sec_per_cycle'], '.3e')}/"
               f"{_fmt(row['end_sec_per_cycle'], '.3e')} s" if row["n_cycles"] else "")
            + (f"  simulator call alone {_fmt(row['run_sec_per_cycle'], '.3e')} s, cycle / call "
               f"first/last {_fmt(row['start_over_run'], '.3f')}/{_fmt(row['end_over_run'], '.3f')}"
               if _clean(row["run_sec_per_cycle"]) is not None else "")
            + (f"  ({row['note']})" if row["note"] else ""))


def format_summary(summary: dict) -> str:
    """Largest real-time DoF per series, slopes, ratios, goals, and the paper's figure."""
    lines = ["series          real-time up to DoF (median / best cycle)   s per joint-cycle (R^2)"]
    for name, s in summary["series"].items():
        fit = s["fit"]
        slope = f"{fit['s_per_joint_cycle']:.3e} (R^2 {fit['r2']:.4f})" if fit else "-"
        rt = f"{s['largest_realtime_dof'] or '-'} / {s['largest_realtime_dof_best'] or '-'}"
        lines.append(f"{name:<15} {rt:>41}   {slope}")
    lines.append(
        f"paper (NEST 2, 2014 desktop): {PAPER_REALTIME_DOF} DoF in real time (Fig. 10); NEST 3.10 "
        f"on this machine (nest-baseline.md): about {NEST_BASELINE_REALTIME_DOF[1]} (1 thread) / "
        f"{NEST_BASELINE_REALTIME_DOF[2]} (2 threads)")
    if summary["speed_ratio"]:
        lines.append("NEST / numba seconds per cycle: " + ", ".join(
            f"{x['dof']} DoF {x['threads']}t {x['loop']}: {x['nest_over_numba']:.0f}x"
            for x in summary["speed_ratio"]))
    for g in summary["goals"]:
        mark = {True: "PASS", False: "FAIL", None: "n/a "}[g["passed"]]
        lines.append(f"[{mark}] {g['goal']} {g['need']}: measured {_fmt(g['measured'], '.4g')}")
    return "\n".join(lines)


def pivot_table(rows: list[dict]) -> str:
    """Markdown: one line per DoF, one column per series: seconds per cycle (rtf)."""
    names = list(dict.fromkeys(series_name(r["backend"], r["threads"], r["loop"]) for r in rows))
    by = {(r["dof"], series_name(r["backend"], r["threads"], r["loop"])): r for r in rows}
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
    """The rows and the goals as Markdown (``bench.md``, for the README)."""
    def cell(value, spec):
        return _fmt(value, spec) if not isinstance(value, str) else value

    lines = ["| DoF | backend | threads | loop | status | build s | s/cycle (median) | p10-p90 s "
             "| RTF | neuron upd/s | syn events/s | peak RSS MiB | load |",
             "|---:|---|---:|---|---|---:|---:|---|---:|---:|---:|---:|---:|"]
    lines = [pivot_table(result["rows"])] + lines
    skipped: dict[str, tuple[int, str]] = {}
    for r in result["rows"]:
        if r["note"].startswith("not "):  # not run / not built: one line per series below
            skipped.setdefault(series_name(r["backend"], r["threads"], r["loop"]),
                               (r["dof"], r["note"]))
            continue
        spread = (f"{_fmt(r['p10_s'], '.3g')}-{_fmt(r['p90_s'], '.3g')}"
                  if r["status"] in ("ok", "over_bound") and r["n_cycles"] else "-")
        lines.append(
            f"| {r['dof']} | {r['backend']} | {r['threads']} | {r['loop']} | {r['status']} | "
            f"{cell(r['build_s'], '.3f')} | {cell(r['sec_per_cycle'], '.4g')} | {spread} | "
            f"{cell(r['rtf'], '.3g')} | {cell(r['neuron_updates_per_s'], '.3g')} | "
            f"{cell(r['synapse_events_per_s'], '.3g')} | {cell(r['peak_rss_mb'], '.0f')} | "
            f"{cell(r['load_1min'], '.1f')} |")
    lines += [f"\n{name}: from {dof} DoF on {note}." for name, (dof, note) in skipped.items()]
    lines += ["", "| series | largest real-time DoF (median) | (best cycle) | s per joint-cycle "
              "| intercept s | R^2 |", "|---|---:|---:|---:|---:|---:|"]
    for name, ser in result["summary"]["series"].items():
        fit = ser["fit"] or {}
        lines.append(f"| {name} | {ser['largest_realtime_dof'] or '-'} | "
                     f"{ser['largest_realtime_dof_best'] or '-'} | "
                     f"{_fmt(fit.get('s_per_joint_cycle', math.nan), '.3e')} | "
                     f"{_fmt(fit.get('intercept_s', math.nan), '.3g')} | "
                     f"{_fmt(fit.get('r2', math.nan), '.4f')} |")
    lines += ["", "| goal (issue 5 section 2) | need | measured | result |", "|---|---|---:|---|"]
    for g in result["summary"]["goals"]:
        mark = {True: "pass", False: "FAIL", None: "not measured"}[g["passed"]]
        lines.append(f"| {g['goal']} | {g['need']} | {_fmt(g['measured'], '.4g')} | {mark} |")
    return "\n".join(lines) + "\n"


OUTPUT_FILES = ("bench.csv", "bench.json", "bench.png", "bench.md")


def claim_out_dir(out_dir: Path, config: BenchConfig, overwrite: bool = False):
    """Own ``out_dir`` for this bench before it starts (refuses another run's outputs without
    ``overwrite``; see :class:`dreach.io.OutputDir`)."""
    import hashlib

    from .io import OutputDir

    sha = hashlib.sha256(repr(config).encode()).hexdigest()
    return OutputDir.claim(out_dir, "bench-realtime", sha, overwrite=overwrite, planned=OUTPUT_FILES,
                           resumable=False)


def ensure_out_dir(out_dir: Path) -> Path:
    """Check the output directory before a long run (raises OutputError naming it)."""
    from .io import ensure_writable_dir

    return ensure_writable_dir(Path(out_dir))

"""Timing the engines: one row per (DoF, loop, threads, preset, backend), interleaved, with the
bounds that keep a slow backend from using up the session, and the optional phase breakdown."""

from __future__ import annotations

import gc
import inspect
import math
import os
import sys
import time
from collections.abc import Callable

import numba
import numpy as np

from ..arms.ik.targets import TargetSet
from ..arms.sim.arm import Arm
from ..exceptions import DreachError
from ..loop import Phase, ReachLoop, SNNController, closed_loop
from ..loop.results import StepLog
from ..loop.reward import compute_reward
from ..snn.nest_backend import NestJointNetworks, import_nest
from ..snn.network import JointNetworks
from ..spec import LOOP_PRESETS, LoopSpec, MetricsSpec, NetworkSpec
from . import machine
from .floor import measure_floor
from .plan import BenchConfig, plan, robot_for
from .policy_call import measure_policy_call
from .rows import empty_row, fill_breakdown, fill_sizes, fill_times
from .summary import summarize


class BackendMissing(Exception):
    """A simulator backend that cannot be imported here (reported as status ``missing``)."""


def load_engine(backend: str) -> type:
    """The engine class of ``backend``; raises BackendMissing when it cannot be imported."""
    try:
        if backend == "nest":
            import_nest()  # nest is optional: one that fails to import is reported (BackendMissing)

    except ImportError as exc:  # the simulator is not installed
        raise BackendMissing(f"{backend}: {exc}") from None
    return NestJointNetworks if backend == "nest" else JointNetworks


def _set_threads(backend: str, engine: type, threads: int) -> dict:
    """Thread setting for one build: numba in-process (``set_num_threads``); otherwise the
    engine's ``threads`` keyword (NEST: ``local_num_threads``). Returns constructor keywords."""
    if backend == "numba":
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
        return int(import_nest().GetKernelStatus("local_num_threads"))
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


class _Samples:
    """Per-cycle wall seconds (whole cycle, network part), spike counts and the network's
    inputs, with the bound rule.

    Up to and including the first timed cycle, the row stops when two consecutive cycles took
    longer than ``bound_s`` (one noisy cycle on a shared machine does not end a series), when one
    cycle took longer than 10 x ``bound_s``, or, without warm-up, when the first cycle is over.
    """

    def __init__(self, warmup: int, bound_s: float) -> None:
        self.warmup, self.bound_s = warmup, bound_s
        self.secs: list[float] = []
        self.snn_s: list[float] = []
        self.run_s: list[float] = []
        self.cpu_s: list[float] = []  # process CPU seconds of the network step (all threads)
        self.counts: list[np.ndarray] = []
        self.inputs: list[tuple] = []  # (angle, target, reward_up, reward_down) of each step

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

    def step(self, *args, **kwargs):
        t0 = time.perf_counter()
        if self.t_first is None:
            self.t_first = t0
        c0 = time.process_time()
        out = self.inner.step(*args, **kwargs)
        c1 = time.process_time()
        t1 = time.perf_counter()
        self.samples.snn_s.append(t1 - t0)
        self.samples.cpu_s.append(c1 - c0)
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
        angle = q[None, :dof].copy()
        samples.inputs.append((angle, target, r_up, r_down))
        t0 = time.perf_counter()
        c0 = time.process_time()
        res = networks.step(angle, target, r_up, r_down, plastic)
        c1 = time.process_time()
        dt = time.perf_counter() - t0
        samples.cpu_s.append(c1 - c0)
        samples.secs.append(dt)
        samples.snn_s.append(dt)
        samples.run_s.append(getattr(networks, "last_run_s", math.nan))
        samples.counts.append(_pop_counts(networks, res))
        if samples.over():
            return
        move = np.zeros_like(q)
        move[:dof] = np.asarray(res.delta_deg)[0]
        q = arm.move(move)  # (robot.still_joints: a still joint may be held)
        dist = np.abs(q[None, :dof] - target)
        r = compute_reward("towards", prev, dist, res.s_up, res.s_down)
        r_up, r_down, prev = r.reward_up, r.reward_down, dist


def _time_full(networks, arm, dof: int, n_cycles: int, samples: _Samples, rng) -> None:
    """Time whole cycles of the closed loop (ReachLoop) (encode, network, decode, arm, reward, log)."""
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
        net = getattr(networks, "net", None)  # the loop's rules as a run of this preset has them
        rules = LoopSpec(**LOOP_PRESETS.get(getattr(net, "preset", "paper"), {}))
        loop = ReachLoop(ctrl, [arm], dof, targets, phases, metrics, [0], StepLog(), rules)
        loop.reset()
        closed_loop(loop, on_step=on_step)
    except _OverBound:
        pass


# ------------------------------------------------------------------------------ breakdown
def variant_spec(net: NetworkSpec, variant: str) -> NetworkSpec:
    """The network with one part switched off: ``silent`` (every Poisson source at rate 0, so
    none is drawn), ``undriven`` (every source drawn, all with weight 0 pA) or ``full``/``frozen``
    (unchanged; :func:`breakdown` steps all but ``full`` with learning off)."""
    if variant in ("full", "frozen"):
        return net
    d = net.model_dump()
    key = {"silent": "rate_hz", "undriven": "weight_pa"}[variant]
    for drive in ("state_drive", "reward_drive", "exploration"):
        d[drive][key] = 0.0
    return NetworkSpec.model_validate(d)


BREAKDOWN_VARIANTS = ("full", "frozen", "undriven", "silent")


def breakdown(engine: type, net: NetworkSpec, dof: int, seed: int, inputs: list[tuple],
              warmup: int, kwargs: dict) -> dict[str, float]:
    """Fastest cycle (CPU seconds of the process, all threads) of each variant of
    :data:`BREAKDOWN_VARIANTS` (:func:`variant_spec`): one fresh build each, all stepped through the row's own inputs
    (angles, targets, rewards), interleaved cycle by cycle so that other load on the machine
    falls on every variant alike; the first ``warmup`` cycles untimed. All but ``full`` step
    with learning off, so each variant's work contains the next one's (with b != 0 a learning
    network flushes its synapses every 1 ms even without a spike)."""
    built: dict = {}
    best = dict.fromkeys(BREAKDOWN_VARIANTS, math.inf)
    try:
        for variant in BREAKDOWN_VARIANTS:
            built[variant] = engine(variant_spec(net, variant), 1, dof, [seed], **kwargs)
        for i, (angle, target, r_up, r_down) in enumerate(inputs):
            for variant, networks in built.items():
                learn = np.full(1, variant == "full")
                t0 = time.process_time()
                networks.step(angle, target, r_up, r_down, learn)
                dt = time.process_time() - t0
                if i >= warmup:
                    best[variant] = min(best[variant], dt)
    finally:
        for networks in built.values():
            if hasattr(networks, "close"):
                networks.close()
    return best


# ------------------------------------------------------------------------------ one row
def bench_one(engine: type, backend: str, dof: int, threads: int, loop: str,
              config: BenchConfig, preset: str = "paper", cpu_mhz: float = math.nan) -> dict:
    """Build one DoF's networks on ``backend`` and time warm-up + timed cycles (batch 1)."""
    net = NetworkSpec(backend=backend, preset=preset)
    row = empty_row(dof, backend, threads, loop, preset)
    fill_sizes(row, net)
    kwargs = _set_threads(backend, engine, threads)
    gc.collect()
    rss_before = machine.rss_mb()
    machine.rss_hwm_reset()
    t0 = time.perf_counter()
    networks = engine(net, 1, dof, [config.seed], **kwargs)
    row["build_s"] = time.perf_counter() - t0
    actual = _engine_threads(backend, networks, threads, dof)
    notes = [] if actual == threads else [f"engine ran {actual} thread(s) at this size"]
    row.update(engine_threads=actual, cpu_mhz=cpu_mhz)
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
    del networks
    row["peak_rss_mb"] = machine.rss_hwm_mb()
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
    fill_times(row, net, samples.secs[kept], samples.snn_s[kept], samples.counts[kept],
               samples.run_s[kept], samples.cpu_s[kept])
    row["status"] = "over_bound" if over else "ok"
    if config.breakdown and not over:
        if backend == "numba" and loop == "snn":
            try:  # a failing breakdown must not lose the row's own measurement
                best = breakdown(engine, net, dof, config.seed, samples.inputs, config.warmup,
                                 kwargs)
            except Exception as exc:
                notes.append(f"breakdown failed: {type(exc).__name__}: {exc}"[:300])
            else:
                fill_breakdown(row, best)
        elif backend != "numba":
            notes.append("breakdown: numba only")
        else:
            notes.append("breakdown: --loop snn rows only")
    row["note"] = "; ".join(notes)
    gc.collect()
    return row


# ------------------------------------------------------------------------------ the run
def run_bench(config: BenchConfig, loader: Callable[[str], type] = load_engine,
              on_row: Callable[[dict], None] | None = None) -> dict:
    """Every (dof, loop, threads, preset, backend) of ``config`` in interleaved order:
    ``{rows, summary}``.

    A backend that cannot be loaded gives ``missing`` rows. Once a (backend, threads, loop,
    preset) series runs over ``max_cycle_s`` (or over ``max_build_s`` to build), or its next DoF
    is predicted to (:func:`predicted_over`), its larger DoF are not built and are reported
    ``over_bound``. A row that raises is reported ``error`` (with the message) and ends its
    series; Ctrl-C ends the run with the rows measured so far (``summary["interrupted"]``).
    """
    config.check()
    load_before = os.getloadavg()
    clock = machine.cpu_clock()
    cpu_mhz = clock["mhz"] if clock["mhz"] is not None else math.nan
    engines: dict[str, type | str | tuple] = {}  # class, missing reason, or ("error", message)
    for backend in config.backends:
        try:
            engines[backend] = loader(backend)
        except BackendMissing as exc:
            engines[backend] = str(exc)
    jit_s = _warm_engines(engines, config)  # a backend that fails here gets 'error' rows
    floor = None
    if config.floor and isinstance(engines.get("numba"), type):
        try:  # what the neuron update and the source draw cost alone (before the rows)
            floor = measure_floor(clock["mhz"])
        except Exception as exc:  # a failing floor must not lose the rows
            floor = {"error": f"{type(exc).__name__}: {exc}"[:300]}
    policy = None
    if config.policy and engines.get("numba") is JointNetworks:  # (not a test double)
        try:  # one SNNPolicy call as a user makes it, to set against the floor
            policy = measure_policy_call(config.seed)
        except Exception as exc:  # a failing measurement must not lose the rows
            policy = {"error": f"{type(exc).__name__}: {exc}"[:300]}
    stopped: dict[tuple, tuple[str, str]] = {}  # series -> (status, why its larger DoF do not run)
    last_row: dict[tuple, dict] = {}  # series -> its last measured row (for the predictions)
    rows: list[dict] = []
    interrupted = False
    for dof, loop, threads, preset, backend in plan(config):
        key = (backend, threads, loop, preset)
        engine = engines[backend]
        row = empty_row(dof, backend, threads, loop, preset)
        skip = predicted_over(last_row.get(key), dof, config)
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
                row = bench_one(engine, backend, dof, threads, loop, config, preset, cpu_mhz)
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
    summary = summarize(rows, clock, floor, policy)
    summary["jit_warmup_s"] = jit_s
    summary["interrupted"] = interrupted
    # other work on the machine skews the figures: keep the 1-minute load average around the run
    summary["load_avg_1min"] = {"before": load_before[0], "after": os.getloadavg()[0]}
    summary["config"] = config.as_dict()
    return {"rows": rows, "summary": summary}


def predicted_over(last: dict | None, dof: int, config: BenchConfig) -> str | None:
    """Why ``dof`` should not be built, scaling the series' last row linearly in DoF (a lower
    bound for NEST, whose cost per joint grows): build time over ``max_build_s``, one cycle over
    10 x ``max_cycle_s``, or memory (5 x with ``--breakdown``) over 80 % of what the machine has
    available."""
    if last is None:
        return None
    scale = dof / last["dof"]
    build_s, cycle_s = last["build_s"] * scale, last["sec_per_cycle"] * scale
    if build_s > config.max_build_s:
        return f"predicted build {build_s:.0f} s > {config.max_build_s:g} s"
    if cycle_s > 10.0 * config.max_cycle_s:
        return f"predicted cycle {cycle_s:.0f} s > 10 x {config.max_cycle_s:g} s"
    avail_mb = machine.available_mb()
    # a breakdown holds its four variants' networks at once, besides the row's own
    builds = 5 if config.breakdown and (last["backend"], last["loop"]) == ("numba", "snn") else 1
    mem_mb = max(last["rss_added_mb"], 0.0) * scale * builds
    if avail_mb is not None and mem_mb > 0.8 * avail_mb:
        return f"predicted memory {mem_mb:.0f} MiB > 80 % of {avail_mb:.0f} MiB available"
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
                    net = NetworkSpec(backend=backend, preset=config.presets[0])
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
    numba.set_num_threads(numba.config.NUMBA_NUM_THREADS)

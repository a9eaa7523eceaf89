"""Where sweep tasks run: local worker processes or a Dask cluster.

An executor takes the tasks in order (most expensive first) and yields ``(task, result)`` as each
finishes, in any order; a result is :func:`dreach.sweep.tasks.run_task`'s dict. A task whose
worker is lost is run again up to ``retries`` times, then yielded with an ``error``. Whatever ends
the driver, its local workers end with it (each child asks the kernel for SIGKILL when its parent
dies, and the driver kills them on every exit it survives).
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import multiprocessing as mp
import os
import signal
import time
import uuid
from collections import Counter, deque
from collections.abc import Iterator
from multiprocessing.connection import wait

from ..exceptions import DreachError
from .tasks import Task, run_task, version_mismatch, versions


def lost_result(task: Task, worker: str, attempts: int, why: str) -> dict:
    """The result of a task given up after its worker was lost ``attempts`` times."""
    return {"worker": worker, "versions": None, "wall_s": 0.0,
            "error": f"its worker was lost {attempts} time{'s' * (attempts != 1)} ({why}); "
                     "sweep.retries bounds the reruns"}


# ------------------------------------------------------------------------------------ local
def _child_init(parent_pid: int) -> None:
    """In a local worker: die with the driver, leave signals to it, one numba thread."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG (Linux): SIGKILL when the parent dies
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent_pid:  # the driver died before the line above
        os._exit(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the whole group: the driver acts
    for name in ("SIGTERM", "SIGHUP"):
        signal.signal(getattr(signal, name), signal.SIG_DFL)


def _child_main(conn, parent_pid: int) -> None:
    """A local worker: run the tasks the driver sends, one at a time, until it sends None."""
    _child_init(parent_pid)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        conn.send(run_task(*msg))


class LocalExecutor:
    """``workers`` processes on this machine (1: in the driver's own process)."""

    name = "local"

    def __init__(self, workers: int, retries: int) -> None:
        self.workers, self.retries = workers, retries
        self.seen: dict[str, dict] = {}

    def __enter__(self) -> LocalExecutor:
        return self

    def __exit__(self, *exc) -> None:
        return None

    def info(self) -> dict:
        """Manifest fields."""
        return {"executor": "local", "scheduler": None, "dashboard": None, "n_workers": self.workers}

    def run(self, payload: dict, tasks: list[Task]) -> Iterator[tuple[Task, dict]]:
        """Yield every task's result as it finishes."""
        if self.workers == 1:
            for task in tasks:
                yield task, run_task(payload, task)
            return
        ctx = mp.get_context("fork")  # as the CLI runs: no re-import of a main script
        queue, attempts, slots = deque(tasks), Counter(), []
        try:
            while queue or any(s["task"] is not None for s in slots):
                while len(slots) < min(self.workers, len(queue) + sum(s["task"] is not None for s in slots)):
                    here, there = ctx.Pipe()
                    proc = ctx.Process(target=_child_main, args=(there, os.getpid()), daemon=True)
                    proc.start()
                    there.close()
                    slots.append({"proc": proc, "conn": here, "task": None})
                for s in list(slots):
                    if s["task"] is None and queue:
                        try:
                            s["conn"].send((payload, queue[0]))
                        except OSError:  # it died while idle: replaced, the task not charged
                            slots.remove(s)
                            s["proc"].join(timeout=5)
                            continue
                        s["task"] = queue.popleft()
                busy = [s for s in slots if s["task"] is not None]
                if busy:
                    wait([s["conn"] for s in busy] + [s["proc"].sentinel for s in busy])
                for s in busy:
                    task = s["task"]
                    res = None
                    try:
                        if s["conn"].poll():
                            res = s["conn"].recv()
                    except (EOFError, OSError):
                        res = None
                    if res is not None:
                        s["task"] = None
                        yield task, res
                    elif not s["proc"].is_alive():
                        slots.remove(s)
                        s["conn"].close()
                        attempts[task] += 1
                        code = s["proc"].exitcode
                        why = f"process {s['proc'].pid} ended with code {code}: killed, or out of memory?"
                        if attempts[task] > self.retries:
                            yield task, lost_result(task, f"local pid {s['proc'].pid}", attempts[task], why)
                        else:
                            queue.appendleft(task)
        finally:
            for s in slots:
                if s["proc"].is_alive():
                    s["proc"].kill()
            for s in slots:
                s["proc"].join(timeout=5)
                s["conn"].close()


# ------------------------------------------------------------------------------------ dask
def _short(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return f"{type(exc).__name__}: {text[:200]}" if text else type(exc).__name__


def _silence(prefix: str) -> dict[str, int]:
    """Mute the loggers under ``prefix`` (each may carry its own level); returns their old levels."""
    # deferred: distributed is the optional dask extra (imported here to create its loggers)
    import distributed  # noqa: F401 - creates its loggers

    names = [prefix] + [n for n in logging.root.manager.loggerDict if n.startswith(prefix + ".")]
    old = {n: logging.getLogger(n).level for n in names}
    for n in names:
        logging.getLogger(n).setLevel(logging.CRITICAL + 1)
    return old


class SchedulerLost(DreachError):
    """The Dask scheduler went away during the sweep."""


# reruns of a task whose finished result was lost with its worker before it was fetched
MAX_REFETCH = 5


class NoWorkers(DreachError):
    """The Dask scheduler stayed up but had no worker for ``sweep.no_worker_timeout_s``."""


class DaskExecutor:
    """A Dask cluster: the scheduler at ``address``, or a local cluster of ``workers`` processes."""

    name = "dask"

    # how long the driver waits for a result before it asks the scheduler for its workers
    poll_s = 1.0

    def __init__(self, address: str | None, workers: int, retries: int, connect_timeout_s: float,
                 no_worker_timeout_s: float = 600.0) -> None:
        self.address, self.workers, self.retries = address, workers, retries
        self.connect_timeout_s, self.no_worker_timeout_s = connect_timeout_s, no_worker_timeout_s
        self.client = self.cluster = None
        self.dashboard: str | None = None
        self.seen: dict[str, dict] = {}

    def _where(self) -> str:
        return f"sweep.dask_address {self.address}" if self.address else "the local Dask cluster"

    def __enter__(self) -> DaskExecutor:
        try:
            # deferred: dask and distributed are the optional dask extra
            import dask
            from dask.distributed import Client, LocalCluster
        except ImportError:
            raise DreachError("sweep.executor: dask needs the dask extra; install it with "
                              "pip install 'dreach[dask]'") from None
        # the driver reports every fault itself, in one line; distributed's own log would add dozens
        self._log_levels = _silence("distributed")
        try:
            with dask.config.set({"distributed.comm.timeouts.connect": f"{self.connect_timeout_s}s"}):
                if self.address:
                    self.client = Client(self.address, timeout=self.connect_timeout_s,
                                         set_as_default=False)
                else:
                    n = self.workers or os.cpu_count() or 1
                    self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                                dashboard_address=":0", silence_logs=logging.CRITICAL)
                    self.client = Client(self.cluster, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            self.__exit__()
            raise DreachError(f"{self._where()}: cannot reach the dask scheduler ({_short(exc)}); "
                              "check that `dask scheduler` runs there, the host and port (default "
                              "8786) and the firewall") from None
        self.address = self.address or self.client.scheduler.address
        try:
            services = self.client.scheduler_info().get("services", {})
            self.dashboard = self.client.dashboard_link if "dashboard" in services else None
        except Exception:  # noqa: BLE001 - no dashboard (bokeh missing, disabled): nothing to show
            self.dashboard = None
        self._check_workers()
        return self

    def _check_workers(self) -> None:
        """Refuse workers whose dreach, numpy or numba differ from the driver's (one line)."""
        try:
            self.client.wait_for_workers(1, timeout=max(self.connect_timeout_s, 60.0))
            got = self.client.run(versions)
        except (OSError, TimeoutError) as exc:
            self.__exit__()
            raise DreachError(f"{self._where()}: no dask worker answered ({_short(exc)}); start "
                              "`dask worker ADDRESS` on the nodes") from None
        mine = versions()
        for addr, theirs in sorted(got.items()):
            bad = version_mismatch(mine, theirs)
            if bad:
                self.__exit__()
                raise DreachError(f"dask worker {addr}: refused, it has {bad}; every node needs the "
                                  "driver's dreach, numpy and numba")
            self.seen[addr] = theirs

    def __exit__(self, *exc) -> None:
        for thing in (self.client, self.cluster):
            if thing is not None:
                with contextlib.suppress(Exception):
                    thing.close(timeout=5) if thing is self.client else thing.close()
        self.client = self.cluster = None
        for name, level in getattr(self, "_log_levels", {}).items():
            logging.getLogger(name).setLevel(level)

    def info(self) -> dict:
        """Manifest fields."""
        return {"executor": "dask", "scheduler": self.address, "dashboard": self.dashboard,
                "n_workers": len(self.seen)}

    def _lost(self, exc: BaseException | None) -> SchedulerLost:
        why = f" ({type(exc).__name__})" if exc is not None else ""
        return SchedulerLost(f"{self._where()}: lost the dask scheduler {self.address}{why}; check "
                             "that it still runs and is reachable; finished tasks are kept: rerun "
                             "with --resume")

    def _no_workers(self) -> NoWorkers:
        return NoWorkers(f"{self._where()}: the dask scheduler {self.address} has had no worker for "
                         f"{self.no_worker_timeout_s:g} s (sweep.no_worker_timeout_s); start `dask "
                         "worker ADDRESS` on the nodes; finished tasks are kept: rerun with --resume")

    def _done_or_idle(self, ac, idle_since: list) -> list:
        """The futures of ``ac`` (``as_completed``) finished by now, waiting up to ``poll_s`` for
        one; while none finishes, raise :class:`NoWorkers` once the scheduler has had no worker
        for ``no_worker_timeout_s`` (``idle_since[0]``: since when, or None)."""
        end = time.monotonic() + self.poll_s
        batch = ac.next_batch(block=False)
        while not batch and time.monotonic() < end:
            time.sleep(0.02)
            batch = ac.next_batch(block=False)
        if batch:
            idle_since[0] = None
            # finished results first: a cancelled future later in the batch raises SchedulerLost
            return sorted(batch, key=lambda f: f.status != "finished")
        # a direct call (scheduler_info() would answer from a cache when the scheduler is gone):
        # unreachable -> OSError, no answer -> TimeoutError, both reported as the scheduler lost
        info = self.client.sync(self.client.scheduler.identity, n_workers=0,
                                callback_timeout=max(self.connect_timeout_s, 10.0))
        if info.get("n_workers", len(info.get("workers", {}))):
            idle_since[0] = None
        else:
            now = time.monotonic()
            idle_since[0] = now if idle_since[0] is None else idle_since[0]
            if now - idle_since[0] >= self.no_worker_timeout_s:
                raise self._no_workers()
        return []

    def run(self, payload: dict, tasks: list[Task]) -> Iterator[tuple[Task, dict]]:
        """Submit every task (priority: the given order) and yield results as they arrive."""
        # deferred: dask and distributed are the optional dask extra
        from dask.distributed import as_completed
        from distributed.client import FutureCancelledError
        from distributed.scheduler import KilledWorker

        run_id = uuid.uuid4().hex[:8]
        futures: dict = {}
        attempts: Counter = Counter()
        refetch: Counter = Counter()  # results lost with their worker before they were fetched

        def submit(task: Task, rank: int):
            key = (f"dreach-{task.cell}-s{'_'.join(map(str, task.seeds))}-{run_id}-{attempts[task]}"
                   f"-{refetch[task]}")
            fut = self.client.submit(run_task, payload, task, key=key, pure=False, priority=rank)
            futures[fut] = (task, rank)
            return fut

        try:
            ac = as_completed([submit(t, len(tasks) - i) for i, t in enumerate(tasks)],
                              loop=self.client.loop, raise_errors=False)
            idle_since: list = [None]
            while not ac.is_empty():
                for fut in self._done_or_idle(ac, idle_since):
                    task, rank = futures.pop(fut)
                    if fut.status == "finished":
                        res = fut.result()
                        if res.get("versions") is not None:
                            self.seen.setdefault(res["worker"], res["versions"])
                        yield task, res
                        continue
                    if fut.status == "cancelled":
                        raise self._lost(None)
                    if fut.status != "error" and refetch[task] < MAX_REFETCH:
                        # "lost": it finished, but its result died with its worker before the
                        # driver fetched it; the task did not fail, so run it again
                        refetch[task] += 1
                        ac.add(submit(task, rank))
                        continue
                    exc = fut.exception()
                    if isinstance(exc, (FutureCancelledError, OSError)):
                        raise self._lost(exc)
                    if isinstance(exc, KilledWorker):
                        attempts[task] += 1
                        last = getattr(exc, "last_worker", None)
                        worker = getattr(last, "address", None) or "a dask worker"
                        if attempts[task] > self.retries:
                            yield task, lost_result(task, worker, attempts[task],
                                                    "the scheduler gave up on it after its workers died: "
                                                    "killed, or out of memory?")
                        else:
                            ac.add(submit(task, rank))
                        continue
                    yield task, {"worker": "a dask worker", "versions": None, "wall_s": 0.0,
                                 "error": _short(exc)}
        except (OSError, TimeoutError) as exc:
            raise self._lost(exc) from None
        finally:
            with contextlib.suppress(Exception):
                self.client.cancel(list(futures), force=True)

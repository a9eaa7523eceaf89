"""Sweeps on local processes and on real Dask clusters (localhost): the same bytes whatever runs
them, nothing shared but the scheduler, resume at task granularity, and faults in one line.

The spec sits in its own directory with relative dataset paths; the driver runs from another
directory and every Dask worker from a third, empty one.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from tiny import ROOT, tiny_spec

pytest.importorskip("distributed")

OUTPUTS = ("targets.csv", "fig8.csv")
DASK = Path(sys.executable).parent / "dask"
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def _spec_dir(tmp: Path, **sweep) -> Path:
    """A sweep spec (2 DoF x 1 learned-target count x 2 seeds, 2 test targets: 4 network tasks
    and 2 baseline tasks) with dataset paths relative to its own directory."""
    d = tmp / "spec"
    (d / "data").mkdir(parents=True, exist_ok=True)
    for split in ("train", "test"):
        for ext in ("csv", "json"):
            shutil.copy(ROOT / f"data/ur5_{split}.{ext}", d / f"data/ur5_{split}.{ext}")
    data = tiny_spec([5, 6], dataset={"train": {"n": 100, "seed": 1, "path": "data/ur5_train.csv"},
                                      "test": {"n": 100, "seed": 2, "path": "data/ur5_test.csv"}},
                     evaluation={"targets": 2}, sweep={"dof": [1, 2], "train_targets": [2], **sweep})
    (d / "sweep.yaml").write_text(yaml.safe_dump(data, sort_keys=False))
    return d / "sweep.yaml"


def _driver(spec: Path, out: Path, *args: str, prelude: str = "", wait: bool = True, **sweep):
    """``dreach run SPEC --out OUT`` from an empty working directory of its own."""
    if sweep:
        data = yaml.safe_load(spec.read_text())
        data["sweep"].update(sweep)
        spec.write_text(yaml.safe_dump(data, sort_keys=False))
    cwd = out.parent / f"cwd_{out.name}"
    cwd.mkdir(exist_ok=True)
    code = f"import sys\n{prelude}\nfrom dreach.cli import main\nsys.argv = ['dreach', *sys.argv[1:]]\nmain()\n"
    cmd = [sys.executable, "-c", code, "run", str(spec), "--out", str(out), "--no-progress", *args]
    if not wait:
        return subprocess.Popen(cmd, cwd=cwd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
    return subprocess.run(cmd, cwd=cwd, env=ENV, capture_output=True, text=True, timeout=300)


def _outputs(out: Path) -> dict[str, bytes]:
    return {n: (out / n).read_bytes() for n in OUTPUTS}


def _manifest(out: Path) -> dict:
    return json.loads((out / "manifest.json").read_text())


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The sweep in one process (sweep.workers 1), the bytes every other way must give."""
    tmp = tmp_path_factory.mktemp("ref")
    spec = _spec_dir(tmp, workers=1)
    res = _driver(spec, tmp / "out")
    assert res.returncode == 0, res.stderr[-3000:]
    return _outputs(tmp / "out")


def _wait_for(cond, timeout: float = 120.0, what: str = "") -> None:
    end = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


def _stored(out: Path) -> int:
    """Results stored: one per (cell, seed), 8 for the whole sweep (the baseline's two tasks hold
    two seeds each)."""
    d = out / ".tasks"
    return len(list(d.glob("*.json"))) if d.is_dir() else 0


def _gone(pid: int) -> bool:
    """The process ended (a zombie not yet reaped by its new parent counts as ended)."""
    try:
        return Path(f"/proc/{pid}/status").read_text().split("State:")[1].split()[0] in ("Z", "X")
    except (FileNotFoundError, IndexError):
        return True


# ----------------------------------------------------------------------------- local processes
def test_local_processes_two_grains_give_the_one_process_bytes(reference, tmp_path):
    spec = _spec_dir(tmp_path)
    for grain in (1, 2):
        out = tmp_path / f"g{grain}"
        res = _driver(spec, out, workers=2, seeds_per_task=grain)
        assert res.returncode == 0, res.stderr[-3000:]
        assert _outputs(out) == reference, grain
        man = _manifest(out)
        assert man["executor"] == "local" and man["status"] == "complete"
        assert man["task_count"] == (6 if grain == 1 else 4) == len(man["tasks"])
        names = list(man["tasks"])
        assert all(man["tasks"][n]["wall_s"] > 0 and "pid" in man["tasks"][n]["worker"] for n in names)
    assert not (tmp_path / "cwd_g1").exists() or not any((tmp_path / "cwd_g1").iterdir())


def test_driver_sigkill_kills_local_workers_resume_runs_only_the_missing_never_another_version(reference, tmp_path):
    spec = _spec_dir(tmp_path)
    out, pids = tmp_path / "out", tmp_path / "pids.txt"
    prelude = ("import os, signal\nfrom dreach.sweep import executors, store\n"
               f"orig_child = executors._child_main\n"
               f"def child(*a):\n    open({str(pids)!r}, 'a').write(f'{{os.getpid()}}\\n')\n"
               "    return orig_child(*a)\n"
               "executors._child_main = child\norig = store.TaskStore.save\ncalls = [0]\n"
               "def save(*a, **k):\n    orig(*a, **k)\n    calls[0] += 1\n"
               "    if calls[0] == 2:\n        os.kill(os.getpid(), signal.SIGKILL)\n"
               "store.TaskStore.save = save\n")
    killed = _driver(spec, out, prelude=prelude, workers=2)
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    children = [int(p) for p in pids.read_text().split()]
    assert len(children) == 2

    _wait_for(lambda: all(_gone(p) for p in children), 10, "the workers to die with the driver")
    stored = sorted((out / ".tasks").glob("*.json"))
    assert len(stored) == 2
    # one of the two as if written by an older dreach, with rows that must never reach targets.csv
    data = json.loads(stored[0].read_text())
    data["key"]["dreach"] = "0.0.1+older"
    data["rows"] = {"train": "", "test": ""}
    stored[0].write_text(json.dumps(data))
    resumed = _driver(spec, out, "--resume", workers=2)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "resuming: 1 of 6 tasks already done" in resumed.stderr
    assert _outputs(out) == reference
    tasks = _manifest(out)["tasks"]
    assert sum(bool(t.get("resumed")) for t in tasks.values()) == 1 and len(tasks) == 6
    assert json.loads(stored[0].read_text())["key"]["dreach"] != "0.0.1+older"


def test_sigterm_stops_the_driver_and_its_workers_in_one_line(tmp_path):
    spec = _spec_dir(tmp_path)
    out, pids = tmp_path / "out", tmp_path / "pids.txt"
    prelude = ("import os\nfrom dreach.sweep import executors\norig_child = executors._child_main\n"
               f"def child(*a):\n    open({str(pids)!r}, 'a').write(f'{{os.getpid()}}\\n')\n"
               "    return orig_child(*a)\nexecutors._child_main = child\n")
    driver = _driver(spec, out, wait=False, prelude=prelude, workers=2)
    try:
        _wait_for(lambda: _stored(out) >= 1 or driver.poll() is not None, 120, "a first result")
        driver.send_signal(signal.SIGTERM)
        _, err = driver.communicate(timeout=60)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert driver.returncode == 143, err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("interrupted by SIGTERM") and "--resume" in lines[0]
    children = [int(p) for p in pids.read_text().split()]
    _wait_for(lambda: all(_gone(p) for p in children), 10, "the workers to end with the driver")
    assert _manifest(out)["status"] == "interrupted" and not list(out.rglob("*.tmp"))


def test_a_task_that_raises_is_one_line_the_others_finish_and_resume_completes(reference, tmp_path):
    spec = _spec_dir(tmp_path, workers=1)
    out = tmp_path / "out"
    prelude = ("from dreach.runs import experiment\norig = experiment.run_in_memory\n"
               "def boom(spec, targets, seeds, names, **k):\n"
               "    if spec.robot.dof == 2 and 'train' in names and 6 in seeds:\n"
               "        raise RuntimeError('boom in the engine')\n"
               "    return orig(spec, targets, seeds, names, **k)\n"
               "experiment.run_in_memory = boom\n")
    res = _driver(spec, out, prelude=prelude)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert "Traceback" not in res.stderr and len(lines) == 2, res.stderr
    assert lines[0].startswith("task dof2_k2 seed 6 failed on ") and "pid" in lines[0]
    assert lines[0].endswith("RuntimeError: boom in the engine")
    assert lines[1].startswith("error: 1 of 6 sweep tasks failed (dof2_k2 seed 6)") and "--resume" in lines[1]
    assert _stored(out) == 7 and not (out / "fig8.csv").exists()
    assert _manifest(out)["status"] == "failed"
    res = _driver(spec, out, "--resume")
    assert res.returncode == 0, res.stderr[-3000:]
    assert "resuming: 5 of 6 tasks already done" in res.stderr
    assert _outputs(out) == reference


def test_a_lost_local_worker_is_retried_a_bounded_number_of_times(tmp_path):
    spec = _spec_dir(tmp_path)
    out = tmp_path / "out"
    prelude = ("import os, signal\nfrom dreach.runs import experiment\norig = experiment.run_in_memory\n"
               "def die(spec, targets, seeds, names, **k):\n"
               "    if spec.robot.dof == 1 and 'ik' in names:\n"
               "        os.kill(os.getpid(), signal.SIGKILL)\n"
               "    return orig(spec, targets, seeds, names, **k)\n"
               "experiment.run_in_memory = die\n")
    res = _driver(spec, out, prelude=prelude, workers=2, retries=1)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert "Traceback" not in res.stderr and len(lines) == 2, res.stderr
    assert lines[0].startswith("task ik_dof1 seeds 5,6 failed on local pid ")
    assert "lost 2 times" in lines[0] and "killed, or out of memory?" in lines[0]
    assert _stored(out) == 4 + 2  # every network task and the other DoF's baseline (2 seeds)


def test_a_task_timeout_fails_the_task_in_one_line(tmp_path):
    spec = _spec_dir(tmp_path, workers=1, task_timeout_s=0.001)
    res = _driver(spec, tmp_path / "out")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    lines = res.stderr.strip().splitlines()
    failed, summary = lines[:-1], lines[-1]
    assert all("timed out after 0.001 s (sweep.task_timeout_s)" in x for x in failed)
    # every network task (seconds of work) times out; an IK baseline task of this tiny grid may
    # finish inside 1 ms (its 2 targets reached in 7 cycles each), and a finished task is kept
    names = [x.split()[1] for x in failed]
    assert sorted(n for n in names if not n.startswith("ik_")) == ["dof1_k2"] * 2 + ["dof2_k2"] * 2
    assert summary.startswith(f"error: {len(failed)} of 6 sweep tasks failed")
    finished_ik = {"ik_dof1", "ik_dof2"} - set(names)
    kept = sorted(p.name for p in (tmp_path / "out" / ".tasks").glob("*.json"))
    assert kept == sorted(f"{t}_seed{s}.json" for t in finished_ik for s in (5, 6))


# ----------------------------------------------------------------------------- Dask
def test_dask_local_cluster_gives_the_same_bytes_and_records_the_workers(reference, tmp_path):
    from dask.distributed import LocalCluster

    spec = _spec_dir(tmp_path)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=50) as cluster:
        res = _driver(spec, tmp_path / "out", executor="dask", dask_address=cluster.scheduler_address,
                      seeds_per_task=2)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"dask scheduler {cluster.scheduler_address}, 2 workers" in res.stderr
    assert _outputs(tmp_path / "out") == reference
    man = _manifest(tmp_path / "out")
    assert man["executor"] == "dask" and man["scheduler"] == cluster.scheduler_address
    assert len(man["workers_seen"]) == 2
    assert all(set(v) == {"dreach", "numpy", "numba"} for v in man["workers_seen"].values())
    assert all(t["worker"] in man["workers_seen"] for t in man["tasks"].values())


def test_dask_worker_with_other_versions_is_refused_in_one_line(tmp_path):
    from dask.distributed import Client, LocalCluster

    def older():
        from dreach.sweep import tasks

        real = tasks.versions
        tasks.versions = lambda: {**real(), "numba": "0.0.1"}

    spec = _spec_dir(tmp_path)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True, dashboard_address=None,
                      silence_logs=50) as cluster, Client(cluster) as client:
        client.run(older)
        res = _driver(spec, tmp_path / "out", executor="dask", dask_address=cluster.scheduler_address)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and "refused, it has numba 0.0.1 (driver " in lines[0], res.stderr


def test_dask_task_whose_workers_die_is_resubmitted_then_reported_in_one_line(tmp_path):
    """The scheduler gives up on a task after its worker died (allowed-failures 0: KilledWorker);
    the driver resubmits it sweep.retries times (0 here), then names the task and the worker."""
    import dask
    from dask.distributed import Client, LocalCluster

    def deadly():  # in each worker: the baseline task of DoF 1 kills its worker process
        import os
        import signal

        from dreach.runs import experiment

        orig = experiment.run_in_memory

        def die(spec, targets, seeds, names, **k):
            if spec.robot.dof == 1 and "ik" in names:
                os.kill(os.getpid(), signal.SIGKILL)
            return orig(spec, targets, seeds, names, **k)

        experiment.run_in_memory = die

    spec = _spec_dir(tmp_path)
    # worker-saturation 1: a worker holds only the task it runs, so its death loses that one alone
    with dask.config.set({"distributed.scheduler.allowed-failures": 0,
                          "distributed.scheduler.worker-saturation": 1.0}), \
            LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                         silence_logs=50) as cluster, Client(cluster) as client:
        client.run(deadly)
        res = _driver(spec, tmp_path / "out", executor="dask", dask_address=cluster.scheduler_address,
                      retries=0)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert "Traceback" not in res.stderr and len(lines) == 3, res.stderr
    assert lines[1].startswith("task ik_dof1 seeds 5,6 failed on tcp://127.0.0.1:")
    assert "lost 1 time (the scheduler gave up on it" in lines[1]
    assert lines[2].startswith("error: 1 of 6 sweep tasks failed (ik_dof1 seeds 5,6)")
    assert _stored(tmp_path / "out") == 6


def test_dask_scheduler_unreachable_is_one_line_exit_2(tmp_path):
    import socket

    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    spec = _spec_dir(tmp_path)
    t0 = time.monotonic()
    res = _driver(spec, tmp_path / "out", executor="dask", dask_address=f"tcp://127.0.0.1:{port}",
                  connect_timeout_s=2)
    assert res.returncode == 2, res.stderr
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and f"tcp://127.0.0.1:{port}" in lines[0] and "dask scheduler" in lines[0]
    assert time.monotonic() - t0 < 60


class Cluster:
    """A `dask scheduler` and `dask worker` processes, each in its own empty working directory."""

    def __init__(self, tmp: Path) -> None:
        self.tmp, self.workers = tmp, []
        self.file = tmp / "scheduler.json"
        (tmp / "sched").mkdir()
        self.scheduler = self._start("sched", "scheduler", "--host", "127.0.0.1", "--port", "0",
                                     "--no-dashboard", "--scheduler-file", str(self.file))
        _wait_for(lambda: self.file.exists() and "address" in self.file.read_text(), 60, "the scheduler")
        self.address = json.loads(self.file.read_text())["address"]

    def _start(self, cwd: str, *args: str) -> subprocess.Popen:
        cmd = [str(DASK)] if DASK.exists() else [sys.executable, "-m", "dask"]
        return subprocess.Popen([*cmd, *args], cwd=self.tmp / cwd, env=ENV, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)

    def add_worker(self) -> subprocess.Popen:
        name = f"w{len(self.workers)}"
        (self.tmp / name).mkdir()
        proc = self._start(name, "worker", self.address, "--nthreads", "1", "--no-nanny",
                           "--no-dashboard")
        self.workers.append(proc)
        return proc

    def wait_workers(self, n: int) -> None:
        from dask.distributed import Client

        with Client(self.address, timeout=30) as client:
            client.wait_for_workers(n, timeout=60)

    def worker_dirs(self) -> list[Path]:
        return [self.tmp / f"w{i}" for i in range(len(self.workers))]

    def close(self) -> None:
        for proc in [*self.workers, self.scheduler]:
            if proc.poll() is None:
                proc.kill()
            proc.wait(timeout=10)


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    c = Cluster(tmp_path_factory.mktemp("cluster"))
    try:
        c.add_worker()
        c.add_worker()
        c.wait_workers(2)
        yield c
    finally:
        c.close()


def test_real_cluster_same_bytes_nothing_written_by_workers(reference, cluster, tmp_path):
    spec = _spec_dir(tmp_path)
    res = _driver(spec, tmp_path / "out", executor="dask", dask_address=cluster.address)
    assert res.returncode == 0, res.stderr[-3000:]
    assert _outputs(tmp_path / "out") == reference
    for d in cluster.worker_dirs():
        assert list(d.iterdir()) == [], d
    assert len(_manifest(tmp_path / "out")["workers_seen"]) == 2


def test_real_cluster_driver_sigkill_then_resume_runs_only_the_missing(reference, cluster, tmp_path):
    spec = _spec_dir(tmp_path)
    out = tmp_path / "out"
    # killed at the first save of a 4th task: exactly 3 tasks are whole (a task's seeds are saved
    # one after another; the baseline's tasks hold two seeds, so 3 or 4 results are stored)
    prelude = ("import os, signal\nfrom dreach.sweep import store\norig = store.TaskStore.save\n"
               "seen = []\ndef save(self, kind, dof, k, seed, rows, info, state):\n"
               "    if info['task'] not in seen:\n"
               "        if len(seen) == 3:\n            os.kill(os.getpid(), signal.SIGKILL)\n"
               "        seen.append(info['task'])\n"
               "    orig(self, kind, dof, k, seed, rows, info, state)\n"
               "store.TaskStore.save = save\n")
    killed = _driver(spec, out, prelude=prelude, executor="dask", dask_address=cluster.address)
    assert killed.returncode == -signal.SIGKILL, killed.stderr[-2000:]
    assert _stored(out) in (3, 4)
    resumed = _driver(spec, out, "--resume", executor="dask", dask_address=cluster.address)
    assert resumed.returncode == 0, resumed.stderr[-3000:]
    assert "resuming: 3 of 6 tasks already done" in resumed.stderr
    assert _outputs(out) == reference
    tasks = _manifest(out)["tasks"]
    assert sum(bool(t.get("resumed")) for t in tasks.values()) == 3
    assert all(t["worker"].startswith("tcp://127.0.0.1:") for t in tasks.values() if not t.get("resumed"))


def test_real_cluster_worker_sigkilled_mid_sweep_same_bytes(reference, cluster, tmp_path):
    spec = _spec_dir(tmp_path)
    out = tmp_path / "out"
    driver = _driver(spec, out, wait=False, executor="dask", dask_address=cluster.address)
    try:
        _wait_for(lambda: _stored(out) >= 1 or driver.poll() is not None, 120, "a first result")
        victim = cluster.workers[0]
        victim.send_signal(signal.SIGKILL)
        victim.wait(timeout=10)
        _, err = driver.communicate(timeout=300)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert driver.returncode == 0, err[-3000:]
    assert _stored(out) == 8
    assert _outputs(out) == reference


def test_real_cluster_scheduler_killed_is_one_line_exit_2(cluster, tmp_path):
    spec = _spec_dir(tmp_path)
    out = tmp_path / "out"
    cluster.add_worker()
    driver = _driver(spec, out, wait=False, executor="dask", dask_address=cluster.address)
    try:
        _wait_for(lambda: _stored(out) >= 1 or driver.poll() is not None, 120, "a first result")
        cluster.scheduler.send_signal(signal.SIGKILL)
        _, err = driver.communicate(timeout=120)
    finally:
        if driver.poll() is None:
            driver.kill()
    assert driver.returncode == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("dask scheduler "), err  # the start line
    assert lines[1].startswith("error: sweep.dask_address tcp://") and "lost the dask scheduler" in lines[1]
    assert "--resume" in lines[1] and _stored(out) >= 1


def test_every_worker_gone_while_the_scheduler_runs_is_one_line_exit_2(tmp_path):
    """The only worker SIGKILLed after a first result: the driver stops after
    sweep.no_worker_timeout_s without a worker, in one line, and keeps what finished."""
    (tmp_path / "own").mkdir()
    c = Cluster(tmp_path / "own")
    try:
        worker = c.add_worker()
        c.wait_workers(1)
        spec = _spec_dir(tmp_path)
        out = tmp_path / "out"
        driver = _driver(spec, out, wait=False, executor="dask", dask_address=c.address,
                         no_worker_timeout_s=3)
        try:
            _wait_for(lambda: _stored(out) >= 1 or driver.poll() is not None, 120, "a first result")
            worker.send_signal(signal.SIGKILL)
            worker.wait(timeout=10)
            t_kill = time.monotonic()
            _, err = driver.communicate(timeout=120)
            waited = time.monotonic() - t_kill
        finally:
            if driver.poll() is None:
                driver.kill()
    finally:
        c.close()
    assert driver.returncode == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 2 and lines[0].startswith("dask scheduler "), err  # the start line
    assert "has had no worker for 3 s" in lines[1] and "--resume" in lines[1], lines[1]
    assert 3 <= waited < 60, waited
    assert 1 <= _stored(out) < 8
    assert _manifest(out)["status"] != "complete"

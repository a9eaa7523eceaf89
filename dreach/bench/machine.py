"""What the benchmark reads about the machine: the CPU clock, this process's memory, the load."""

from __future__ import annotations

import math
import re
import resource
import shutil
import subprocess


def cpu_clock(cpuinfo: str = "/proc/cpuinfo", lscpu: str = "lscpu") -> dict:
    """The CPU clock in MHz and where it was read: ``{"mhz": float | None, "source": str}``.

    /proc/cpuinfo's ``cpu MHz`` (the fastest core's current clock), else lscpu's ``CPU max MHz``
    or ``CPU MHz``; ``mhz`` is None (and ``source`` says so) where neither gives one.
    """
    try:
        with open(cpuinfo) as handle:
            mhz = [float(m) for m in re.findall(r"^cpu MHz\s*:\s*([0-9.]+)", handle.read(), re.M)]
    except OSError:
        mhz = []
    if mhz and max(mhz) > 0:
        return {"mhz": max(mhz), "source": f"{cpuinfo} 'cpu MHz' (fastest core, current clock)"}
    lscpu = shutil.which(lscpu)
    if lscpu:
        try:
            text = subprocess.run([lscpu], capture_output=True, text=True, timeout=10).stdout
        except (OSError, subprocess.SubprocessError):
            text = ""
        for field in ("CPU max MHz", "CPU MHz"):
            m = re.search(rf"^{field}:\s*([0-9.]+)", text, re.M)
            if m and float(m.group(1)) > 0:
                return {"mhz": float(m.group(1)), "source": f"lscpu '{field}'"}
    return {"mhz": None, "source": f"no 'cpu MHz' in {cpuinfo}, no MHz from lscpu"}


def rss_hwm_reset() -> None:
    """Reset the kernel's RSS high-water mark of this process (Linux >= 4.0), if allowed."""
    try:
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
    except OSError:
        pass


def proc_kib(path: str, field: str) -> float | None:
    """A ``field: N kB`` line of a /proc file in KiB (None where unavailable)."""
    try:
        with open(path) as handle:
            return float(re.search(rf"{field}:\s+(\d+)", handle.read()).group(1))
    except (OSError, AttributeError):
        return None


def rss_mb() -> float:
    """This process's resident memory now (VmRSS) in MiB (NaN where unavailable)."""
    kib = proc_kib("/proc/self/status", "VmRSS")
    return math.nan if kib is None else kib / 1024.0


def rss_hwm_mb() -> float:
    """This process's RSS high-water mark (VmHWM) in MiB; ru_maxrss where /proc is absent."""
    kib = proc_kib("/proc/self/status", "VmHWM")
    if kib is not None:
        return kib / 1024.0
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def available_mb() -> float | None:
    """MemAvailable in MiB (None where unavailable)."""
    kib = proc_kib("/proc/meminfo", "MemAvailable")
    return None if kib is None else kib / 1024.0

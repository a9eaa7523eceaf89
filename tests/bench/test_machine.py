"""``dreach.bench.machine``: the CPU clock reader."""

from __future__ import annotations

from dreach.bench import machine


def test_cpu_clock_from_cpuinfo_lscpu_or_unknown(tmp_path):
    info = tmp_path / "cpuinfo"
    info.write_text("processor\t: 0\ncpu MHz\t\t: 2599.998\nprocessor\t: 1\ncpu MHz\t\t: 3100.5\n")
    got = machine.cpu_clock(str(info))
    assert got["mhz"] == 3100.5 and "cpu MHz" in got["source"]
    info.write_text("processor\t: 0\n")
    got = machine.cpu_clock(str(info), lscpu="no-such-lscpu-here")
    assert got["mhz"] is None and str(info) in got["source"]
    fake = tmp_path / "lscpu"
    fake.write_text("#!/bin/sh\necho 'Model name:  X'\necho 'CPU max MHz: 4200.0000'\n")
    fake.chmod(0o755)
    got = machine.cpu_clock(str(tmp_path / "missing"), lscpu=str(fake))
    assert got == {"mhz": 4200.0, "source": "lscpu 'CPU max MHz'"}

"""Projected wall time of a sweep on N workers, from the task times a sweep's manifest recorded.

``python -m dreach.sweep.projection SAMPLE_DIR --spec experiments/fig8.yaml`` fits the cost model
(CPU seconds = a x cost, through the origin, network and baseline tasks apart) to the sample's
tasks, predicts every task of the spec (once by the model alone, once with the sampled tasks at
their measured time), and schedules them as the executors do (most expensive first, each to the
next free worker) on 1, 2, 10, 100 and 600 workers. What it prints is docs/sweeps.md's table.
"""

from __future__ import annotations

import heapq
import json
import sys
from pathlib import Path

from ..loop.build import load_targets
from ..spec import load_spec
from .tasks import make_tasks


def fit(tasks: dict) -> dict[str, float]:
    """Seconds per cost unit for network (snn) and baseline (ik) tasks, least squares through 0."""
    out = {}
    for kind in ("snn", "ik"):
        pts = [(t["cost"], t["cpu_s"]) for name, t in tasks.items()
               if name.startswith("ik_") == (kind == "ik") and t.get("cpu_s") and "error" not in t]
        if pts:
            out[kind] = sum(c * s for c, s in pts) / sum(c * c for c, _ in pts)
    return out


def makespan(times: list[float], n_workers: int) -> float:
    """Wall time of ``times`` taken longest first, each by the first worker free."""
    free = [0.0] * min(n_workers, max(len(times), 1))
    for t in sorted(times, reverse=True):
        heapq.heapreplace(free, free[0] + t)
    return max(free)


def main(argv: list[str]) -> int:
    if len(argv) != 3 or argv[1] != "--spec":
        print("usage: python -m dreach.sweep.projection SAMPLE_DIR --spec SPEC", file=sys.stderr)
        return 2
    manifest = json.loads((Path(argv[0]) / "manifest.json").read_text())
    rate = fit(manifest["tasks"])
    print("sample tasks (CPU s, wall s, cost, CPU s per cost unit):")
    for name, t in sorted(manifest["tasks"].items(), key=lambda kv: -kv[1]["cost"]):
        print(f"  {name:24s} {t['cpu_s']:8.1f} {t['wall_s']:8.1f} {t['cost']:8.1f} "
              f"{t['cpu_s'] / t['cost']:.4f}")
    print("fit: " + ", ".join(f"{k} {v:.4f} s per unit" for k, v in rate.items()))
    spec = load_spec(argv[2])
    n_test = len(load_targets(spec, "test", spec.evaluation.targets))
    tasks = make_tasks(spec, n_test)
    model = [rate["ik" if t.kind == "ik" else "snn"] * t.cost for t in tasks]
    # the sample's tasks are tasks of the spec (same cell, same seed): their measured time replaces
    # the model's (a baseline task of the sample holds fewer seeds: scaled by its cost)
    measured = manifest["tasks"]
    mixed = []
    for t, m in zip(tasks, model):
        hit = measured.get(t.name)
        if hit is None and t.kind == "ik":
            hit = next((v for k, v in measured.items() if k.split(" ")[0] == t.cell), None)
        mixed.append(m if hit is None else hit["cpu_s"] * t.cost / hit["cost"])
    for label, times in (("cost model", model), ("cost model, sampled tasks as measured", mixed)):
        total = sum(times)
        print(f"{argv[2]} ({label}): {len(tasks)} tasks, {total / 3600:.2f} CPU h, longest "
              f"{max(times):.0f} s (1/{total / max(times):.0f} of the work)")
        one = makespan(times, 1)
        for n in (1, 2, 10, 100, 600):
            wall = makespan(times, n)
            print(f"  {n:4d} workers: {wall / 60:8.1f} min, {one / wall:6.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

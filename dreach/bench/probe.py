"""How fast each joint's trained, frozen network moves it up and down: the learned policy's margin.

Trains a spec's schedule (closed loop, nothing written), then gives every joint's network, from
fresh state holding the trained weights, a target 200 deg above and then 200 deg below its start,
learning frozen, and averages its move per cycle. A joint whose slower direction moves it less than
~0.5 deg per cycle cannot cover the 100-400 deg of the farthest UR5 test targets within the 1000-cycle timeout
(docs/fig8_analysis.md). Run: ``python -m dreach.bench.probe SPEC [--per-joint] [--trace JOINT]``.
"""

from __future__ import annotations

import argparse
import sys
from typing import NamedTuple

import numpy as np

from ..exceptions import DreachError
from ..loop import ReachLoop, SNNController, closed_loop, train_phases
from ..loop.build import fresh_with_weights, load_targets, make_arms, make_networks
from ..loop.results import StepLog
from ..snn.coding import pathway_means
from ..spec import ExperimentSpec, load_spec

PROBE_OFFSET_DEG = 200.0
PROBE_CYCLES = 12
PROBE_SKIP = 2  # start-up cycles left out of the mean (the latched sign, the first spikes)


class Probe(NamedTuple):
    """Per run and joint: mean move toward a target above (``up_deg``) and below (``down_deg``),
    both positive when the joint moves the right way [deg per cycle]; pathway means after training
    (runs, joints, 4: smaller->up, smaller->down, greater->up, greater->down) [pA]; whether every
    training target was reached."""

    up_deg: np.ndarray
    down_deg: np.ndarray
    pathways_pa: np.ndarray
    train_reached: bool

    @property
    def slowest_deg(self) -> np.ndarray:
        """(runs, joints) speed in the slower direction."""
        return np.minimum(self.up_deg, self.down_deg)


class _Tracing(SNNController):
    """The controller, keeping per cycle every joint's error (angle - target), the dopamine levels
    it was given and its four pathway means after the cycle."""

    def __init__(self, networks) -> None:
        super().__init__(networks)
        self.trace: list[np.ndarray] = []

    def step(self, active, angle_deg, target_deg, reward_up, reward_down, plastic,
             keep_traces=None):
        out = super().step(active, angle_deg, target_deg, reward_up, reward_down, plastic,
                           keep_traces)
        pm = pathway_means(np.asarray(self.networks.weights()))
        self.trace.append(np.concatenate([(angle_deg - target_deg)[..., None], reward_up[..., None],
                                          reward_down[..., None], pm], axis=-1))
        return out


def probe(spec: ExperimentSpec, trace: list | None = None) -> Probe:
    """Train ``spec``'s schedule for its seeds, then measure every joint's frozen policy; with
    ``trace`` (a list), append per training cycle a (runs, joints, 7) array: error [deg], reward
    up, reward down, the four pathway means [pA]."""
    seeds, dof = list(spec.runs.seeds), spec.robot.dof
    nets = make_networks(spec, seeds)
    ctrl = _Tracing(nets) if trace is not None else SNNController(nets)
    loop = ReachLoop(ctrl, make_arms(spec, len(seeds)), dof, load_targets(spec, "train"),
                     train_phases(spec), spec.metrics, seeds, StepLog(False), spec.loop)
    loop.reset()
    res = closed_loop(loop)
    if trace is not None:
        trace.extend(ctrl.trace)
    speeds = []
    for sign in (1.0, -1.0):
        frozen = fresh_with_weights(spec, seeds, nets)
        angle = np.zeros((len(seeds), dof))
        target = np.full_like(angle, sign * PROBE_OFFSET_DEG)
        zero = np.zeros_like(angle)
        moves = [frozen.step(angle, target, zero, zero, np.zeros(len(seeds), dtype=bool)).delta_deg
                 for _ in range(PROBE_CYCLES)]
        speeds.append(sign * np.mean(moves[PROBE_SKIP:], axis=0))
    return Probe(speeds[0], speeds[1], pathway_means(np.asarray(nets.weights())),
                 all(r["reached"] for r in res.target_rows))


def summary(p: Probe) -> str:
    """One line: the slowest, 10th percentile and median speed, and how many are below 1 deg."""
    v = p.slowest_deg
    return (f"{v.size} joint policies: slowest {v.min():.2f}, 10th percentile {np.percentile(v, 10):.2f}, "
            f"median {np.median(v):.2f} deg/cycle; below 1 deg/cycle: {int((v < 1.0).sum())}; "
            f"training targets all reached: {p.train_reached}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m dreach.bench.probe", description=__doc__.splitlines()[0])
    ap.add_argument("spec", help="experiment spec (its robot, network, schedule and runs.seeds)")
    ap.add_argument("--per-joint", action="store_true", help="print every run's joints too")
    ap.add_argument("--trace", metavar="JOINT", type=int, default=None,
                    help="print the last --cycles training cycles of joint JOINT (1-based) of the "
                    "first seed: error, dopamine given, pathway means")
    ap.add_argument("--cycles", type=int, default=50, help="cycles of --trace (default 50)")
    args = ap.parse_args(argv)
    trace: list | None = [] if args.trace is not None else None
    try:
        spec = load_spec(args.spec)
        if args.trace is not None and not 1 <= args.trace <= spec.robot.dof:
            raise DreachError(f"--trace: joint {args.trace} not in 1..{spec.robot.dof}")
        p = probe(spec, trace)
    except DreachError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if trace:
        print(f"seed {spec.runs.seeds[0]}, joint {args.trace}, training cycles {len(trace)}: "
              "cycle, error (deg), dopamine up/down, then smaller->up, smaller->down, greater->up, "
              "greater->down (pA)")
        for c in range(max(0, len(trace) - args.cycles), len(trace)):
            e, ru, rd, *pw = trace[c][0, args.trace - 1]
            print(f"{c:6d} {e:+8.2f} {ru:4.2f} {rd:4.2f}  " + " ".join(f"{w:5.0f}" for w in pw))
    if args.per_joint:
        for b, seed in enumerate(spec.runs.seeds):
            cells = [f"j{j + 1} {' '.join(f'{w:.0f}' for w in p.pathways_pa[b, j])} | "
                     f"up {p.up_deg[b, j]:+.2f} down {p.down_deg[b, j]:+.2f}" for j in range(spec.robot.dof)]
            print(f"seed {seed}: " + "; ".join(cells))
    print(summary(p))
    return 0


if __name__ == "__main__":
    sys.exit(main())

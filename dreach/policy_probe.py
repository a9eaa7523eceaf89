"""How fast each joint's trained, frozen network moves it up and down: the learned policy's margin.

Trains a spec's schedule (closed loop, nothing written), then gives every joint's network, from
fresh state holding the trained weights, a target 200 deg above and then 200 deg below its start,
learning frozen, and averages its move per cycle. A joint whose slower direction moves it less than
~0.5 deg per cycle cannot cover the 100-400 deg of the farthest UR5 test targets within the 1000-cycle timeout
(docs/fig8_analysis.md). Run: ``python -m dreach.policy_probe SPEC [--per-joint]``.
"""

from __future__ import annotations

import argparse
import sys
from typing import NamedTuple

import numpy as np

from .exceptions import DreachError
from .experiment import fresh_with_weights, load_targets, make_arms, make_networks
from .results import StepLog, pathway_means
from .runner import SNNController, closed_loop, train_phases
from .spec import ExperimentSpec, load_spec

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


def probe(spec: ExperimentSpec) -> Probe:
    """Train ``spec``'s schedule for its seeds, then measure every joint's frozen policy."""
    seeds, dof = list(spec.runs.seeds), spec.robot.dof
    nets = make_networks(spec, seeds)
    res = closed_loop(SNNController(nets), make_arms(spec, len(seeds)), dof, load_targets(spec, "train"),
                      train_phases(spec), spec.metrics, seeds, StepLog(False),
                      reward_scale_deg=spec.network.reward_scale_deg)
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
    ap = argparse.ArgumentParser(prog="python -m dreach.policy_probe", description=__doc__.splitlines()[0])
    ap.add_argument("spec", help="experiment spec (its robot, network, schedule and runs.seeds)")
    ap.add_argument("--per-joint", action="store_true", help="print every run's joints too")
    args = ap.parse_args(argv)
    try:
        spec = load_spec(args.spec)
        p = probe(spec)
    except DreachError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.per_joint:
        for b, seed in enumerate(spec.runs.seeds):
            cells = [f"j{j + 1} {' '.join(f'{w:.0f}' for w in p.pathways_pa[b, j])} | "
                     f"up {p.up_deg[b, j]:+.2f} down {p.down_deg[b, j]:+.2f}" for j in range(spec.robot.dof)]
            print(f"seed {seed}: " + "; ".join(cells))
    print(summary(p))
    return 0


if __name__ == "__main__":
    sys.exit(main())

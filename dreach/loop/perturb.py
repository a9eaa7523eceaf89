"""Changes of the arm during a run (a phase's ``perturb``): where every controller meets them.

The loop senses and actuates the arm through :class:`ArmChanges` alone, so the spiking networks,
the IK controller and an outside agent all meet the same changed arm. Sensing: a controller (and
the reward, which is computed from what the sensors read) sees each driven joint at its true angle
plus the phase's ``offset`` plus Gaussian ``noise``; the reach rules and the end-effector error
score the true angle. Actuation: the controller's move of a joint is delayed by ``delay`` cycles,
then multiplied by -1 (``reverse``), the ``gain`` and 0 (``lock``), and the arm's speed and joint
limits apply to what results, as they do without a change.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

# first word of the noise's random key: (this, run seed, phase index, cycle in the phase)
NOISE_KEY = 0x5E45


@dataclass(frozen=True)
class Perturbation:
    """One change in force during a phase: its kind, the driven joints (0-based), its value."""

    kind: str
    joints: tuple[int, ...]
    value: float | None = None

    def label(self) -> tuple[str, str, str]:
        """(kind, joints, value) as targets.csv writes them: joints space-separated, value %g."""
        value = "" if self.value is None else f"{self.value:g}"
        return self.kind, " ".join(str(j) for j in self.joints), value


def phase_changes(schedule) -> list[tuple[Perturbation, ...]]:
    """Per phase of a spec's ``schedule``: the changes in force during it (its own, and those of
    earlier phases with ``scope: rest``, in the order they were given)."""
    kept: list[Perturbation] = []
    out = []
    for phase in schedule:
        own = [Perturbation(p.kind, tuple(p.joints), p.value) for p in phase.perturb]
        out.append((*kept, *own))
        kept += [q for q, p in zip(own, phase.perturb, strict=True) if p.scope == "rest"]
    return out


class ArmChanges:
    """Per phase, per driven joint: the move factor, sensor offset and noise SD [deg] and delay
    [cycles] that a phase's changes add up to (factors multiply, offsets add, noise SDs add in
    quadrature, delays add)."""

    def __init__(self, phases: list, dof: int) -> None:
        n = max(len(phases), 1)
        self.dof = dof
        self.factor = np.ones((n, dof))
        self.offset_deg = np.zeros((n, dof))
        self.noise_var = np.zeros((n, dof))
        self.delay = np.zeros((n, dof), dtype=np.int64)
        self.link_scale = np.ones((n, dof))  # the link after each driven joint, x its length
        self.labels: list[tuple[str, str, str]] = []
        for k, phase in enumerate(phases):
            changes = getattr(phase, "perturb", ())
            for p in changes:
                j = list(p.joints)
                if p.kind == "reverse":
                    self.factor[k, j] *= -1.0
                elif p.kind == "gain":
                    self.factor[k, j] *= p.value
                elif p.kind == "lock":
                    self.factor[k, j] = 0.0
                elif p.kind == "offset":
                    self.offset_deg[k, j] += p.value
                elif p.kind == "noise":
                    self.noise_var[k, j] += p.value ** 2
                elif p.kind == "delay":
                    self.delay[k, j] += int(p.value)
                elif p.kind == "link":
                    self.link_scale[k, j] *= p.value
                else:
                    raise ValueError(f"unknown perturbation kind {p.kind!r}")
            parts = [p.label() for p in changes]
            self.labels.append((";".join(x[0] for x in parts) or "none",
                                ";".join(x[1] for x in parts), ";".join(x[2] for x in parts)))
        self.noise_sd = np.sqrt(self.noise_var)
        self.any = any(getattr(p, "perturb", ()) for p in phases)
        self.max_delay = int(self.delay.max()) if self.delay.size else 0
        self._last = len(phases) - 1
        self.links = bool(np.any(self.link_scale != 1.0))
        self._robots: dict = {}

    def scaled_robot(self, robot, phase_ix: int):
        """The robot description of phase ``phase_ix`` (``robot`` itself where no link changes):
        the origin of the joint after each scaled link (or the tool's) moved by the factor."""
        scale = self.link_scale[min(int(phase_ix), self._last)]
        if np.all(scale == 1.0):
            return robot
        key = scale.tobytes()
        if key not in self._robots:
            origins, tool = robot.origins.copy(), robot.tool_origin.copy()
            for j, s in enumerate(scale):
                frame = origins[j + 1] if j + 1 < robot.n_joints else tool
                frame[:3, 3] *= s
            self._robots[key] = replace(robot, origins=origins, tool_origin=tool, _cache={})
        return self._robots[key]

    def _live(self, phase_ix: np.ndarray) -> np.ndarray:
        return np.minimum(phase_ix, self._last)

    def sense(self, angle_deg: np.ndarray, phase_ix: np.ndarray, seeds: np.ndarray,
              cycle: np.ndarray) -> np.ndarray:
        """What the sensors read of the driven joints' (B, dof) true angles [deg]: plus the
        offset and, where the phase has noise, a normal draw keyed by (run seed, phase, cycle in
        the phase), so a run's readings do not depend on its batch-mates or on a resume."""
        live = self._live(phase_ix)
        seen = angle_deg + self.offset_deg[live]
        sd = self.noise_sd[live]
        for b in np.flatnonzero(sd.any(axis=1)):
            rng = np.random.default_rng([NOISE_KEY, int(seeds[b]), int(phase_ix[b]), int(cycle[b])])
            seen[b] += rng.standard_normal(self.dof) * sd[b]
        return seen

    def actuate(self, delta_deg: np.ndarray, phase_ix: np.ndarray, history: np.ndarray,
                rows: np.ndarray) -> np.ndarray:
        """The moves (R, dof) the arm is commanded for the runs ``rows`` (R,) from the
        controller's ``delta_deg`` (R, dof): delayed through ``history`` (B, dof, max_delay:
        ``[..., k]`` the command of k + 1 cycles ago, updated here), then times the factor."""
        live = self._live(phase_ix[rows])
        if self.max_delay:
            full = np.concatenate([delta_deg[:, :, None], history[rows]], axis=-1)
            delayed = np.take_along_axis(full, self.delay[live][:, :, None], axis=-1)[:, :, 0]
            history[rows] = full[:, :, :self.max_delay]
            delta_deg = delayed
        return delta_deg * self.factor[live]

    def same_delay(self, a: int, b: int) -> bool:
        """Whether phases ``a`` and ``b`` delay every joint alike (else the commands in flight
        are dropped at the change)."""
        a, b = min(a, self._last), min(b, self._last)
        return bool(np.array_equal(self.delay[a], self.delay[b]))

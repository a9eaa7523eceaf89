"""The ``schedule`` section: the phases of training, each a reward, a goal and a length, and the
changes of the arm that start with a phase (``perturb``, docs/adaptation.md)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    Field,
    field_validator,
    model_serializer,
    model_validator,
)

from ..files.io import excerpt
from .base import CHAIN_MAX_DOF, SpecModel, StepCount, TargetCount

PERTURB_KINDS = ("reverse", "gain", "offset", "noise", "delay", "lock", "link")
# allowed value per kind (inclusive bounds; None: the kind takes no value)
PERTURB_VALUES: dict[str, tuple[float, float] | None] = {
    "reverse": None, "gain": (0.25, 4.0), "offset": (-90.0, 90.0), "noise": (0.0, 30.0),
    "delay": (1, 50), "lock": None, "link": (0.25, 4.0),
}


class PerturbSpec(SpecModel):
    """A change of the arm at the start of a phase (docs/adaptation.md): on the driven joints
    ``joints`` (0-based, as steps.csv's ``joint``), ``reverse`` (commanded move -> -move),
    ``gain`` (value x the commanded move, 0.25-4), ``offset`` (the sensor reads value deg off,
    -90 to 90), ``noise`` (Gaussian sensor noise of value deg SD per cycle, 0-30), ``delay`` (a
    command takes effect value cycles late, 1-50), ``lock`` (the joint does not move) or ``link``
    (the link after the joint, to the next joint or the tool, is value x its length, 0.25-4)."""

    kind: Literal["reverse", "gain", "offset", "noise", "delay", "lock", "link"]
    joints: list[Annotated[int, Field(ge=0, le=CHAIN_MAX_DOF - 1)]] = Field(
        min_length=1, description="driven joints it applies to (0-based)")
    value: float | None = Field(None, description="gain factor, offset or noise SD [deg], delay "
                                "[cycles]; none for reverse and lock")
    scope: Literal["rest", "phase"] = Field(
        "rest", description="rest: from this phase to the end of the schedule; phase: this phase only")

    @field_validator("joints")
    @classmethod
    def _unique_joints(cls, joints: list[int]) -> list[int]:
        if len(set(joints)) != len(joints):
            raise ValueError(f"a joint is given twice: {joints}")
        return joints

    @model_validator(mode="after")
    def _value_fits_kind(self) -> PerturbSpec:
        allowed = PERTURB_VALUES[self.kind]
        if allowed is None:
            if self.value is not None:
                raise ValueError(f"value: {self.kind} takes no value (got {excerpt(self.value)})")
            return self
        lo, hi = allowed
        if self.value is None or not lo <= self.value <= hi:
            raise ValueError(f"value: {self.kind} needs a value in {lo:g}-{hi:g} (got "
                             f"{excerpt(self.value)})")
        if self.kind == "delay" and self.value != int(self.value):
            raise ValueError(f"value: delay is a whole number of cycles (got {self.value:g})")
        return self


class PhaseSpec(SpecModel):
    """One phase of the schedule: a reward function, the goal it is scored by, its length, and
    the changes of the arm that start with it (``perturb``)."""

    reward: Literal["towards", "away", "none"]
    goal: Literal["towards", "away"] | None = Field(
        None, description="reach criterion; default: the reward's, and towards for none"
    )
    targets: TargetCount | None = Field(None, description="length in targets")
    steps: StepCount | None = Field(None, description="length in control steps")
    name: str | None = None
    perturb: list[PerturbSpec] = Field(default_factory=list, description="changes of the arm "
                                       "applied at the phase's start (docs/adaptation.md)")

    @model_serializer(mode="wrap")
    def _drop_no_perturb(self, handler):
        # no perturbation is left out, so specs from before the field dump the same
        data = handler(self)
        if isinstance(data, dict) and not data.get("perturb"):
            data.pop("perturb", None)
        return data

    @model_validator(mode="after")
    def _one_length(self) -> PhaseSpec:
        if (self.targets is None) == (self.steps is None):
            raise ValueError("give exactly one of targets or steps (a positive integer)")
        return self

    @property
    def resolved_goal(self) -> str:
        """The goal the phase is scored by."""
        if self.goal is not None:
            return self.goal
        return "away" if self.reward == "away" else "towards"



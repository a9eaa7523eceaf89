"""The ``output`` section: where a run writes and what."""

from __future__ import annotations

from pydantic import (
    Field,
)

from .base import SpecModel


class OutputSpec(SpecModel):
    """Where results go and how much is written."""

    dir: str = "results/default"
    steps_csv: bool = Field(True, description="write steps.csv (one row per step and joint)")
    plots: bool = Field(True, description="write the PNG plots")
    checkpoint_s: float = Field(
        10.0, ge=0.0, le=86400.0,
        description="resume checkpoints: at a target boundary once this many wall seconds have "
        "passed since the last one (0: at every target boundary); always at each stage's end")



"""The ``runs`` section (the seeds of the runs side by side) and the ``sweep`` section (Fig. 8's
grid of cells and where its tasks run)."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import (
    Field,
    model_validator,
)

from .base import CHAIN_MAX_DOF, MAX_RUNS, MAX_SEED, SpecModel, TargetCount


class RunsSpec(SpecModel):
    """Independent runs (seeds) of the experiment."""

    seeds: list[Annotated[int, Field(ge=0, le=MAX_SEED)]] = Field(
        default_factory=lambda: [0], min_length=1, max_length=MAX_RUNS,
        description="one independent run per seed (unique: a run is a function of spec and seed)")

    @model_validator(mode="after")
    def _unique(self) -> RunsSpec:
        seen = set()
        for s in self.seeds:
            if s in seen:
                raise ValueError(f"seed {s} appears twice; seeds must be unique")
            seen.add(s)
        return self


class SweepSpec(SpecModel):
    """A grid over DoF and the number of initially learned targets (paper Fig. 8)."""

    dof: list[Annotated[int, Field(ge=1, le=CHAIN_MAX_DOF)]] = Field(..., min_length=1, max_length=4096)
    train_targets: list[TargetCount] = Field(..., min_length=1, max_length=1000)
    workers: int = Field(0, ge=0, le=1024, description="local processes, or the workers of a local "
                         "Dask cluster (0: one per core)")
    executor: Literal["local", "dask"] = Field("local", description="where tasks run")
    dask_address: str | None = Field(None, description="dask scheduler (default: a local cluster)")
    seeds_per_task: int = Field(1, ge=1, le=MAX_RUNS, description="seeds of one cell run together "
                                "in one task (the grain; the results are the same for any value)")
    retries: int = Field(2, ge=0, le=100, description="reruns of a task whose worker was lost "
                         "(killed, out of memory) before it is reported failed")
    task_timeout_s: float | None = Field(None, gt=0.0, le=7 * 86400.0, description="a task running "
                                         "longer fails (default: no limit)")
    connect_timeout_s: float = Field(10.0, gt=0.0, le=3600.0, description="wait this long for the "
                                     "dask scheduler")
    no_worker_timeout_s: float = Field(600.0, gt=0.0, le=7 * 86400.0, description="dask: stop (finished "
                                       "tasks kept for --resume) once the scheduler has had no worker "
                                       "for this long")
    keep_weights: bool = Field(False, description="write each cell's trained weights "
                               "(weights/dof{d}_k{k}.npz, all seeds)")



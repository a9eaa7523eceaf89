"""What every section of the spec shares: the frozen, strict base model (no unknown key, no NaN, no
boolean for a number), the size limits and the field types."""

from __future__ import annotations

from typing import Annotated, Any, get_args

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    field_validator,
)

UR5_DOF = 6
CHAIN_MAX_DOF = 4096

# Sizes beyond these are refused with the limit named (a typo, not an experiment).
MAX_TARGETS = 1_000_000
MAX_STEPS = 1_000_000_000
MAX_RUNS = 1024
MAX_SEED = 2**63 - 1
MAX_POPULATION = 10_000

PositiveMs = Annotated[float, Field(gt=0.0)]
PositiveInt = Annotated[int, Field(gt=0)]
TargetCount = Annotated[int, Field(gt=0, le=MAX_TARGETS)]
StepCount = Annotated[int, Field(gt=0, le=MAX_STEPS)]


def _allows_bool(annotation: Any) -> bool:
    """Whether a field's type takes a boolean (bool itself, or Any, inside any wrapper)."""
    if annotation is bool or annotation is Any:
        return True
    return any(_allows_bool(a) for a in get_args(annotation))


def _holds_bool(value: Any) -> bool:
    if isinstance(value, bool):
        return True
    if isinstance(value, list | tuple):
        return any(_holds_bool(v) for v in value)
    return False


class SpecModel(BaseModel):
    # floats are finite everywhere (no field documents NaN or inf)
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)

    @field_validator("*", mode="before")
    @classmethod
    def _no_bool_for_numbers(cls, value: Any, info: Any) -> Any:
        """``dof: yes`` is not 1: a boolean is refused where the field does not take one."""
        field = cls.model_fields.get(info.field_name) if info.field_name else None
        if field is not None and _holds_bool(value) and not _allows_bool(field.annotation):
            raise ValueError("a boolean is not allowed here; give a number or a name")
        return value



"""What every section of the spec shares: the frozen, strict base model (no unknown key, no NaN, no
boolean for a number), the size limits, the field types and the one-line form of a validation
error."""

from __future__ import annotations

import re
from typing import Annotated, Any, get_args

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
)

from ..files.io import excerpt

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


# ------------------------------------------------------------------------- one-line errors
def _format_loc(loc: tuple[Any, ...]) -> str:
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif isinstance(part, str) and part.startswith(("function-", "literal[", "tagged")):
            continue
        else:
            text = str(part)
            out += ("." if out else "") + (text if text.isidentifier() else repr(text))
    return out or "(top level)"


_AGENT_FIELD = re.compile(r"reward|observe_error|modes|n_envs")
_AGENT_SECTION = re.compile(r"(^|\.)(agents\[\d+\]|controller)$")
_FIELD_PATH = re.compile(r"[A-Za-z_]\w*(\[\d+\])*(\.[A-Za-z_]\w*(\[\d+\])*)+")
_FIELD_NAME = re.compile(r"[A-Za-z_]\w*(\[\d+\])*(\.[A-Za-z_]\w*(\[\d+\])*)*")


def format_validation_error(source: str, exc: ValidationError, within: tuple[str, ...] = ()) -> str:
    """The first error of ``exc`` as one line: file, field path, value given, what is allowed
    (``within``: the path of the validated section in its file, for a section validated alone)."""
    err = exc.errors(include_url=False)[0]
    path = _format_loc((*within, *err.get("loc", ())))
    msg = err.get("msg", "invalid").replace("Value error, ", "")
    head = msg.split(": ", 1)
    if len(head) == 2 and path.endswith("(top level)") and _FIELD_PATH.fullmatch(head[0]):
        # a check across sections names the field it found wrong: that is the path
        path, msg = head[0], head[1]
    elif len(head) == 2 and within and not err.get("loc") and _FIELD_NAME.fullmatch(head[0]):
        path, msg = f"{path}.{head[0]}", head[1]  # a section's check naming its field (in it)
    elif len(head) == 2 and head[0] == "value" and ".perturb[" in path:
        path, msg = f"{path}.{head[0]}", head[1]  # a PerturbSpec check naming its field
    elif len(head) == 2 and _AGENT_FIELD.fullmatch(head[0]) and _AGENT_SECTION.search(path):
        path, msg = f"{path}.{head[0]}", head[1]  # an agent's check naming its field
    if err.get("type") == "extra_forbidden":
        msg = "unknown key (misspelt?)"
    given = err.get("input")
    given_txt = "" if isinstance(given, dict) or err.get("type") == "missing" else \
        f" (got {excerpt(given)})"
    more = len(exc.errors()) - 1
    tail = f" [+{more} more]" if more > 0 else ""
    return " ".join(f"{source}: {path}: {msg}{given_txt}{tail}".splitlines())  # one line, always

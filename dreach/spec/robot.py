"""The ``robot`` section: which arm, how many joints the network drives, how the arm is stepped. A
``kind: urdf`` robot is checked against its description (:mod:`dreach.urdf`)."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import (
    AliasChoices,
    Field,
    model_validator,
)

from ..exceptions import DreachError, RobotError
from ..urdf.describe import BUILTIN, builtin_robot, describe, user_robot
from .base import CHAIN_MAX_DOF, UR5_DOF, SpecModel


class RobotSpec(SpecModel):
    """Which arm, how many joints the network drives, and how the arm is stepped.

    ``kind: urdf`` takes either ``name`` (a built-in arm of example-robot-data, see ``dreach
    robots``) or ``path`` + ``tool_link`` (+ optionally ``joints``, every movable joint between
    the URDF's root and the tool) for a user's own URDF; ``dof`` then defaults to all its joints.
    """

    kind: Literal["ur5", "chain", "urdf"] = Field(
        "ur5", description="the UR5, a generated serial chain, or an arm from a URDF"
    )
    name: str | None = Field(None, description="urdf: a built-in robot (dreach robots)")
    path: str | None = Field(None, description="urdf: a URDF file (package:// meshes resolved)")
    tool_link: str | None = Field(None, description="urdf with path: the tool frame's link")
    joints: list[str] | None = Field(
        None, description="urdf with path: the joints between base and tool (default: all)"
    )
    dof: int = Field(
        UR5_DOF,
        validation_alias=AliasChoices("dof", "controlled_joints"),
        ge=1,
        le=CHAIN_MAX_DOF,
        description="ur5 and urdf: joints the SNN drives (the first k; the others sit at their IK "
        "angle; urdf default: all); chain: number of revolute joints (1-4096)",
    )
    stepping: Literal["kinematic", "dynamic"] = Field(
        "kinematic",
        description="kinematic: joints placed, speed limit enforced; dynamic: pybullet position "
        "control stepped for the 150 ms of a cycle",
    )
    max_speed_deg_s: float = Field(
        180.0, gt=0.0, description="joint speed limit (UR5: 180 deg/s; a URDF's own lower limits apply too)"
    )
    position_gain: float | None = Field(
        None, gt=0.0, le=1.0, description="dynamic: pybullet POSITION_CONTROL's positionGain "
        "(None: pybullet's default, 0.1); higher holds a pose closer against gravity")
    velocity_gain: float | None = Field(
        None, gt=0.0, le=1.0, description="dynamic: pybullet POSITION_CONTROL's velocityGain "
        "(None: pybullet's default, 1.0)")
    still_joints: Literal["follow", "hold"] = Field(
        "follow", description="dynamic: a joint the controller leaves still (a move of exactly 0) "
        "is commanded, from its second still cycle on, follow: the angle read (the paper's command; "
        "under gravity it follows the joint's sag); hold: the angle read when it stopped (a "
        "position servo's held setpoint); kinematic stepping: the same either way")
    gui: bool = Field(False, description="open the pybullet GUI (needs a display)")

    @model_validator(mode="before")
    @classmethod
    def _urdf_dof_default(cls, data: Any) -> Any:
        if isinstance(data, dict) and data.get("kind") == "urdf" and not {"dof", "controlled_joints"} & set(data):
            try:
                data = {**data, "dof": describe_fields(data).n_joints}
            except DreachError as exc:
                raise ValueError(str(exc)) from None
        return data

    @model_validator(mode="after")
    def _dof_fits_robot(self) -> RobotSpec:
        if self.kind == "ur5" and self.dof > UR5_DOF:
            raise ValueError(f"dof {self.dof} is out of range for the ur5; allowed: 1-{UR5_DOF}")
        if self.kind != "urdf":
            extra = [k for k in ("name", "path", "tool_link", "joints") if getattr(self, k) is not None]
            if extra:
                raise ValueError(f"{extra[0]} is only for kind: urdf")
            return self
        try:
            robot = describe_fields(self.model_dump())
        except DreachError as exc:
            raise ValueError(str(exc)) from None
        if self.dof > robot.n_joints:
            raise ValueError(f"dof {self.dof} is out of range for {robot.name}; allowed: 1-{robot.n_joints}")
        return self

    @property
    def n_joints(self) -> int:
        """Joints of the arm model (6 for the UR5 whatever ``dof`` is)."""
        if self.kind == "urdf":
            return describe(self).n_joints
        return UR5_DOF if self.kind == "ur5" else self.dof


def describe_fields(data: dict):
    """The robot of a ``kind: urdf`` mapping (RobotError on a bad one)."""
    name, path = data.get("name"), data.get("path")
    if (name is None) == (path is None):
        raise RobotError("kind urdf needs exactly one of name (a built-in robot) or path (a URDF file)")
    if name is not None:
        if data.get("tool_link") is not None or data.get("joints") is not None:
            raise RobotError(f"tool_link and joints are only for path; {name} has its own "
                             "(dreach robots lists them)")
        if name not in BUILTIN:
            raise RobotError(f"unknown robot {name!r}; allowed: {', '.join(BUILTIN)}")
        return builtin_robot(name)
    if not isinstance(path, str) or not isinstance(data.get("tool_link"), str):
        raise RobotError("kind urdf with path needs tool_link (the tool frame's link)")
    joints = data.get("joints")
    if joints is not None and not (isinstance(joints, list) and all(isinstance(j, str) for j in joints)):
        raise RobotError("joints must be a list of joint names")
    return user_robot(path, data["tool_link"], None if joints is None else tuple(joints))



"""The arms' descriptions: the built-in arms (example-robot-data's URDFs), the generated serial
chain and a user's URDF, each one :class:`~dreach.urdf.robot.Robot` (joints, limits, tool,
forward kinematics in numpy). Below the spec: a ``kind: urdf`` robot is checked against its
description when the spec is read."""

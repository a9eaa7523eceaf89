"""Errors dreach reports to the user as one line (the CLI exits with code 2 on these)."""


class DreachError(Exception):
    """Base of every error that is the user's input, not a bug: the CLI prints it on one line."""


class SpecError(DreachError):
    """An experiment spec that cannot be read or does not validate."""


class DatasetError(DreachError):
    """A dataset CSV (or its JSON sidecar) that is missing, damaged or does not fit the robot."""


class RobotError(DreachError):
    """An unknown robot, joint or an out-of-range degree of freedom."""


class GoalError(DreachError):
    """An IK goal, base or tool frame that is not a finite pose or position of an allowed shape."""


class IKDidNotConverge(DreachError):
    """Inverse kinematics found no solution within the tolerances."""


class OutputError(DreachError):
    """An output path that cannot be written."""


class WeightsError(DreachError):
    """A weights checkpoint that does not match the network it is loaded into."""


class EnvError(DreachError, ValueError):
    """An env action or reset option that is not of its documented type or range (a ValueError
    too, as Gymnasium code expects of a bad action)."""

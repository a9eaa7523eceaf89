"""The robot arm (pybullet UR5 or a generated serial chain) and its forward kinematics."""

from .arm import Arm, command_arms, robot_limits_deg, ur5_urdf_path

__all__ = ["Arm", "command_arms", "robot_limits_deg", "ur5_urdf_path"]

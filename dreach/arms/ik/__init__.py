"""Inverse kinematics (placo / pinocchio) and the IK-checked target datasets."""

from .solver import IKResult, RobotModel, fk_world, load_robot_model, solve_ik, solve_position

__all__ = ["IKResult", "RobotModel", "fk_world", "load_robot_model", "solve_ik", "solve_position"]

"""Inverse kinematics (placo / pinocchio) and the IK-checked target datasets."""

from .solver import IKResult, RobotModel, load_robot_model, solve_ik

__all__ = ["IKResult", "RobotModel", "load_robot_model", "solve_ik"]

"""The robot arms: their descriptions (describe: the built-ins, a generated chain, a user's URDF),
the simulated arm in pybullet (sim) and inverse kinematics (ik)."""

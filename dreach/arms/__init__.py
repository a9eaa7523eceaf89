"""The robot arms a spec names: the simulated arm in pybullet (sim) and inverse kinematics (ik),
both over the arms' descriptions (:mod:`dreach.urdf`)."""

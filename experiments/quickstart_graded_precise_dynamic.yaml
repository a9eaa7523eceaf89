# quickstart_graded_precise.yaml with pybullet's dynamics: position-controlled joints, gravity on,
# position_gain 1.0 (pybullet's default 0.1 lets the arm sag) and still_joints hold (a joint the
# network leaves still holds its setpoint, not following its sag; docs/precision.md).
name: quickstart_graded_precise_dynamic
robot:
  kind: ur5
  dof: 6
  stepping: dynamic
  position_gain: 1.0
  still_joints: hold
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network:
  preset: graded_precise
schedule:
  - {reward: towards, targets: 3}
evaluation: {learning: frozen, targets: 25, baseline: true}
runs:
  seeds: [0]
output:
  dir: results/quickstart_graded_precise_dynamic

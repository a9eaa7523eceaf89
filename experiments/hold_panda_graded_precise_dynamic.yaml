# panda_graded_precise_dynamic.yaml held: every test target held for 1000 cycles (hold.csv: its
# last 100), under pybullet's dynamics (position control, gravity on), position_gain 1.0 and
# still_joints hold (a joint the network leaves still holds its setpoint; docs/precision.md).
name: hold_panda_graded_precise_dynamic
robot:
  kind: urdf
  name: panda
  stepping: dynamic
  position_gain: 1.0
  still_joints: hold
dataset:
  train: {n: 10, seed: 1, path: ../data/panda_train.csv}
  test: {n: 25, seed: 2, path: ../data/panda_test.csv}
network:
  preset: graded_precise
schedule:
  - {reward: towards, targets: 3}
evaluation: {learning: frozen, targets: 25, baseline: true}
runs:
  seeds: [0]
output:
  dir: results/hold_panda_graded_precise_dynamic
metrics: {hold_steps: 1000, timeout_steps: 2000, hold_report_steps: 100}

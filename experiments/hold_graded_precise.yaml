# The 1000-cycle hold (hold_graded.yaml) with preset graded_precise (docs/precision.md).
name: hold_graded_precise
robot:
  kind: ur5
  dof: 6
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
  dir: results/hold_graded_precise
metrics: {hold_steps: 1000, timeout_steps: 2000, hold_report_steps: 100}

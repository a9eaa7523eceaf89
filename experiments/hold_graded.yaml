# A held target: quickstart_graded with every target held for 1000 cycles (timeout 2000), to
# measure how still the arm stays at a reached target (docs/precision.md).
name: hold_graded
robot:
  kind: ur5
  dof: 6
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network:
  preset: graded
schedule:
  - {reward: towards, targets: 3}
evaluation: {learning: frozen, targets: 25, baseline: true}
runs:
  seeds: [0]
output:
  dir: results/hold_graded
metrics: {hold_steps: 1000, timeout_steps: 2000}

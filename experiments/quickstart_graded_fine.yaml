# The quickstart with preset graded_fine: graded on a 0.05 ms grid, 0.36 deg per step of the
# subtract block's code, twice the simulation cost (docs/precision.md).
name: quickstart_graded_fine
robot:
  kind: ur5
  dof: 6
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network:
  preset: graded_fine
schedule:
  - {reward: towards, targets: 3}
evaluation: {learning: frozen, targets: 25, baseline: true}
runs:
  seeds: [0]
output:
  dir: results/quickstart_graded_fine

# The quickstart with preset graded_precise: graded with a second subtract block on the angle modulo
# 180 deg (0.18 deg per step of its code) near the target, on graded's 0.1 ms grid (docs/precision.md).
name: quickstart_graded_precise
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
  dir: results/quickstart_graded_precise

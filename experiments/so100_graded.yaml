# so100.yaml with preset graded (docs/precision.md).
name: so100_graded
robot:
  kind: urdf
  name: so100
dataset:
  train: {n: 10, seed: 1, path: ../data/so100_train.csv}
  test: {n: 25, seed: 2, path: ../data/so100_test.csv}
network:
  preset: graded
schedule:
  - {reward: towards, targets: 3}
evaluation: {learning: frozen, targets: 25, baseline: true}
runs:
  seeds: [0]
output:
  dir: results/so100_graded

# panda.yaml with preset graded (docs/precision.md): the same 3 training targets, the same 25 test
# targets frozen, beside the IK controller.
name: panda_graded
robot:
  kind: urdf
  name: panda
dataset:
  train: {n: 10, seed: 1, path: ../data/panda_train.csv}
  test: {n: 25, seed: 2, path: ../data/panda_test.csv}
network:
  preset: graded
schedule:
  - {reward: towards, targets: 3}
evaluation: {learning: frozen, targets: 25, baseline: true}
runs:
  seeds: [0]
output:
  dir: results/panda_graded

# panda.yaml with preset graded (docs/precision.md) and 6 training targets instead of 3: with 3,
# joint 1 moves down only once, by 8 deg, too little to learn that direction, and a graded
# approach (no overshoot) learns only the directions it travels.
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
  - {reward: towards, targets: 6}
evaluation: {learning: frozen, targets: 25, baseline: true}
runs:
  seeds: [0]
output:
  dir: results/panda_graded

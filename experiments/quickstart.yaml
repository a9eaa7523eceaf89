# Quickstart: the UR5 with all six joints driven by the network, the paper's values.
name: quickstart
robot:
  kind: ur5
  dof: 6
dataset:
  train: {n: 100, seed: 1, path: data/ur5_train.csv}
  test: {n: 100, seed: 2, path: data/ur5_test.csv}
network:
  preset: paper
schedule:
  - {reward: towards, targets: 3}
runs:
  seeds: [0]
output:
  dir: results/quickstart

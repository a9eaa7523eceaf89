# The quickstart with preset graded: the state drive follows the magnitude of the subtract block's
# output, so joints slow down near their targets and stop at them (docs/precision.md). Same
# training and test targets, seed and IK baseline as experiments/quickstart.yaml.
name: quickstart_graded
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
  dir: results/quickstart_graded

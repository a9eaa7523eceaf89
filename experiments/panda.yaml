# The Franka Emika Panda (7 DoF, example-robot-data) with every joint driven by the network, run as
# the quickstart is: learn towards 3 training targets, then score the 25 committed test targets
# with learning frozen, beside the classical IK controller. Targets: `dreach gen-dataset --spec
# experiments/panda.yaml` (positions in the Panda's sampled workspace box, orientation within
# +-0.6 rad of the tool's at the home pose, IK solutions nearest the home pose).
name: panda
robot:
  kind: urdf
  name: panda
dataset:
  train: {n: 10, seed: 1, path: ../data/panda_train.csv}
  test: {n: 25, seed: 2, path: ../data/panda_test.csv}
network:
  preset: dreach
schedule:
  - {reward: towards, targets: 3}
evaluation: {learning: frozen, targets: 25, baseline: true}
runs:
  seeds: [0]
output:
  dir: results/panda

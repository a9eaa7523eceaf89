# The SO-100 (5 DoF, example-robot-data) with every joint driven by the network, run as the
# quickstart is: learn towards 3 training targets, then score the 25 committed test targets with
# learning frozen, beside the classical IK controller. Targets: `dreach gen-dataset --spec
# experiments/so100.yaml` (a 5-joint arm reaches almost no sampled 6-D pose, so each target is the
# FK pose of a configuration drawn within the limits, solved by IK from the home pose). Its URDF
# limits the joints to 57 deg/s (8.6 deg per 150 ms cycle).
name: so100
robot:
  kind: urdf
  name: so100
dataset:
  train: {n: 10, seed: 1, path: ../data/so100_train.csv}
  test: {n: 25, seed: 2, path: ../data/so100_test.csv}
network:
  preset: dreach
schedule:
  - {reward: towards, targets: 3}
evaluation: {learning: frozen, targets: 25, baseline: true}
runs:
  seeds: [0]
output:
  dir: results/so100

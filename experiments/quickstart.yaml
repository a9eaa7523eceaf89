# Quickstart (what `make run` runs): the UR5 with all six joints driven by the network. It learns
# towards 3 training targets, then is scored on the first 25 targets of the committed test set with
# learning frozen, beside the classical IK controller. Preset dreach: the paper's values except the
# dopamine baseline b = 0.05 (with the paper's b = 0 nothing is unlearned) and a graded, gentler
# reward (docs/presets.md, docs/fig8_analysis.md).
name: quickstart
robot:
  kind: ur5
  dof: 6
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network:
  preset: dreach
schedule:
  - {reward: towards, targets: 3}
evaluation: {learning: frozen, targets: 25, baseline: true}
runs:
  seeds: [0]
output:
  dir: results/quickstart

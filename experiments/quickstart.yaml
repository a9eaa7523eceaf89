# Quickstart (what `make run` runs): the UR5 with all six joints driven by the network. It learns
# towards 3 training targets, then is scored on the first 25 targets of the committed test set with
# learning frozen, beside the classical IK controller. Preset graded_precise, the one to use (and
# what a spec without `network:` gets): the subtract block's magnitude drives the network, and a
# second block on the angle modulo 180 deg refines it near the target (docs/precision.md).
# experiments/quickstart_dreach.yaml is the same with preset dreach, the paper's model.
name: quickstart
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
  dir: results/quickstart

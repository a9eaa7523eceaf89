# The SNN with preset graded (the graded state drive, docs/precision.md) and the IK controller on
# the targets of experiments/rl_vs_snn.yaml: the same DoF, training targets, test targets and
# seeds, no RL agent (their rows are in rl_vs_snn's run, which this one extends):
# `dreach rl-compare experiments/rl_vs_snn_graded.yaml`. A few CPU minutes.
name: rl_vs_snn_graded
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: graded}
evaluation: {learning: frozen, baseline: true, targets: 50}
runs: {seeds: [0, 1, 2]}
output: {dir: results/rl_vs_snn_graded, steps_csv: false, plots: false}
comparison:
  dof: [1, 3, 6]
  snn_train_targets: [1, 3, 10]
  agents: []

# A sample of experiments/fig8.yaml's tasks (the same cells and seed, fewer of them) whose task
# times docs/sweeps.md reports: DoF 1, 3, 6 x learned targets 1, 10 x seed 0 x 100 test targets.
name: fig8_sample
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: dreach}
sweep:
  dof: [1, 3, 6]
  train_targets: [1, 10]
  workers: 2
evaluation: {learning: frozen, baseline: true}
runs: {seeds: [0]}
output: {dir: results/fig8_sample, steps_csv: false, plots: false}

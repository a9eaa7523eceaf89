# Paper Fig. 8 at a size that runs here in minutes: DoF 1-6 x initially learned targets
# {1, 3, 5, 10} x 3 runs x the first 20 test targets (the full grid is experiments/fig8.yaml).
name: fig8_small
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: dreach}
sweep:
  dof: [1, 2, 3, 4, 5, 6]
  train_targets: [1, 3, 5, 10]
  workers: 0
  seeds_per_task: 3  # the 3 seeds of a cell in one engine: fewer idle SIMD lanes on 2 cores
evaluation: {learning: frozen, baseline: true, targets: 20}
runs: {seeds: [0, 1, 2]}
output: {dir: results/fig8_small, steps_csv: false}

# experiments/fig8_small.yaml (DoF 1-6 x initially learned targets {1, 3, 5, 10} x 3 runs x the first
# 20 test targets) with preset graded, scored by a tighter rule: mean joint distance < 1 deg held
# for 100 cycles. The full grid by this rule is experiments/fig8_graded_1deg.yaml.
name: fig8_small_graded_1deg
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: graded}
metrics: {reach_deg: 1.0}
sweep:
  dof: [1, 2, 3, 4, 5, 6]
  train_targets: [1, 3, 5, 10]
  workers: 0
  seeds_per_task: 3  # the 3 seeds of a cell in one engine: fewer idle SIMD lanes on 2 cores
evaluation: {learning: frozen, baseline: true, targets: 20}
runs: {seeds: [0, 1, 2]}
output: {dir: results/fig8_small_graded_1deg, steps_csv: false}

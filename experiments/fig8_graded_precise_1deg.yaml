# Paper Fig. 8 with preset graded_precise (the default), scored by a tighter rule: mean joint
# distance < 1 deg held for 100 cycles (UR5, DoF 1-6 x initially learned targets 1-10 x 10 runs x 100 test targets).
# experiments/fig8_graded_1deg.yaml is the same grid with preset graded.
name: fig8_graded_precise_1deg
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: graded_precise}
sweep:
  dof: [1, 2, 3, 4, 5, 6]
  train_targets: [1, 2, 3, 4, 5, 6, 7, 8, 9, 10]
  workers: 0
  seeds_per_task: 10  # the 10 seeds of a cell in one engine: fewer idle SIMD lanes on 2 cores
evaluation: {learning: frozen, baseline: true}
metrics: {reach_deg: 1.0}
runs: {seeds: [0, 1, 2, 3, 4, 5, 6, 7, 8, 9]}
output: {dir: results/fig8_graded_precise_1deg, steps_csv: false}

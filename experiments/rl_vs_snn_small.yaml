# The comparisons cut down to run in a few minutes on 2 cores (CI, a first look):
# `dreach rl-compare experiments/rl_vs_snn_small.yaml`. UR5 at 1 and 3 DoF, 2 seeds, the first 10
# test targets: the SNN from 1 and 3 training targets, PPO to 10 000 environment steps and SAC at
# 1 DoF to 3000 (neither has learned much there), and SAC + HER at 1 DoF to 3000 steps with one
# bisection round, which learns the joint to >= 95 % by the full rule on both seeds (the test suite
# checks it). This checks the whole pipeline (per-seed cells, mean and SD, the budget search, the
# table at 95 %, the ratios, plot, timing.json); it does not measure the comparison.
name: rl_vs_snn_small
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: dreach}
evaluation: {learning: frozen, baseline: true, targets: 10}
runs: {seeds: [0, 1]}
output: {dir: results/rl_vs_snn_small, steps_csv: false, plots: false}
comparison:
  dof: [1, 3]
  snn_train_targets: [1, 3]
  seeds: [0, 1]
  workers: 0
  agents:
    - {kind: sac, dof: [1], budgets: [1000, 3000]}
    - {kind: ppo, budgets: [1000, 10000]}
    - {kind: sac_her, dof: [1], budgets: [1000, 3000], search_steps: 1}

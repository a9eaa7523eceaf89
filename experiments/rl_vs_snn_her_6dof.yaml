# The companion of experiments/rl_vs_snn_her.yaml at 6 DoF: the strongest agents there, with
# budgets that start where they are still under 95 % reached, so that each seed's budget to 95 %
# is bracketed and bisected (a measurement, not an upper bound). TQC + HER (the best whole-arm
# agent of rl_vs_snn_her.yaml, where two seeds were at 95 % already at its smallest budget,
# 10 000), per-joint TD3 + HER (two seeds at 95 % at 2 500 there) and per-joint TQC + HER (not in
# rl_vs_snn_her.yaml), beside the SNN (presets dreach and graded_precise, one training target)
# and the IK controller, on the very targets, rules and seeds of rl_vs_snn_her.yaml. docs/rl.md
# combines the two runs: for these three agents at 6 DoF the rows of this one, for the rest those
# of rl_vs_snn_her.yaml (the same agent, seed and budget give the same snapshot in both: one
# learning run per seed, scored at each budget).
#
# Cost, estimated from rl_vs_snn_her.yaml's 6-DoF jobs (CPU seconds on a 2-core machine shared
# with other jobs): TQC + HER to 12 500 steps ~150 a seed, the per-joint agents to 5000 ~40, each
# unlearned snapshot's scoring (50 timeouts of 1000 cycles) 25-50; the SNN and IK ~1 min. About
# 20-25 min of CPU in all; two worker processes.
name: rl_vs_snn_her_6dof
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: dreach}
evaluation: {learning: frozen, baseline: true, targets: 50}
runs: {seeds: [0, 1, 2]}
output: {dir: results/rl_vs_snn_her_6dof, steps_csv: false, plots: false}
comparison:
  dof: [6]
  snn_train_targets: [1]
  snn_presets: [dreach, graded_precise]   # the paper's reproduction and the default network
  seeds: [0, 1, 2]
  workers: 0
  goal_reached_pct: 95
  agents:
    # defaults of dreach.agents.learn.DEFAULTS; 12 500: seed 0 at 100 % there in rl_vs_snn_her
    - {kind: tqc_her, dof: [6], budgets: [5000, 10000, 12500], search_steps: 3}
    # 1000 = learning_starts: the policy not yet trained, well under 95 %
    - {kind: td3_her_joint, dof: [6], budgets: [1000, 2500, 5000], search_steps: 3}
    - {kind: tqc_her_joint, dof: [6], budgets: [1000, 2500, 5000], search_steps: 3}

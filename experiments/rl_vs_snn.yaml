# The first comparison: plain SAC and PPO (no goal relabelling) on a budget grid. The comparison as
# an RL practitioner would set it up (HER, whole arm and per joint, a budget search to 95 %) is
# experiments/rl_vs_snn_her.yaml with its 6-DoF companion rl_vs_snn_her_6dof.yaml (docs/rl.md).
#
# The spiking network beside reinforcement-learning agents (stable-baselines3 SAC and PPO) and the
# IK controller on the same test targets, UR5 with 1, 3 and 6 DoF: `dreach rl-compare
# experiments/rl_vs_snn.yaml` (needs the rl extra). Every controller is scored frozen on the first
# 50 test targets by the paper's reach rules; the table adds the environment steps and CPU seconds
# each used to learn. An agent learns once per seed up to its largest budget and is scored at every
# budget (its learning curve); the SNN learns from 1, 3 and 10 training targets. 3 seeds each
# (comparison.seeds for the agents, runs.seeds for the SNN): comparison.csv has the mean and SD
# over seeds. docs/rl.md has the results, the plot and what each budget costs.
#
# Cost: SAC (gradient_steps 4) ~7 ms CPU per env step, so its 1e5 steps ~700 CPU s per (DoF,
# seed): 9 such trainings; PPO's 3e5 steps 80-200 CPU s each, 9 too. Scoring ~0.5-1 ms a cycle:
# an agent that has not learned times out on all 50 targets (50 000 cycles, 25-50 CPU s a cell;
# ~2.5e6 cycles over the 81 agent cells). The SNN and IK cells a few minutes. The (kind, DoF,
# seed) trainings run 2 at a time on a 2-core machine (workers: 0, one per core), longest first:
# the whole run took 2 h 4 min wall here (12 259 CPU s; SAC 78 %, PPO 16 %, SNN 5 % of the wall
# time: timing.json). For a first look in a few minutes: experiments/rl_vs_snn_small.yaml.
name: rl_vs_snn
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: dreach}
evaluation: {learning: frozen, baseline: true, targets: 50}
runs: {seeds: [0, 1, 2]}
output: {dir: results/rl_vs_snn, steps_csv: false, plots: false}
comparison:
  dof: [1, 3, 6]
  snn_train_targets: [1, 3, 10]
  seeds: [0, 1, 2]
  workers: 0
  agents:
    # defaults of dreach.rl.DEFAULTS (docs/rl.md: how they were chosen, what a step costs); TD3
    # (kind: td3) is available but not in this run
    - {kind: sac, budgets: [1000, 3000, 10000, 30000, 100000]}
    - {kind: ppo, budgets: [1000, 10000, 100000, 300000]}

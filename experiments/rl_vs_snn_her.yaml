# The spiking network beside the strongest agents set up as an RL practitioner would: SAC and TQC
# with hindsight experience replay on the goal view of the env (whole arm), SAC + HER as one
# shared per-joint policy (the network's information structure), and PPO on normalised
# observations; the IK controller beside them. UR5 with 1, 3 and 6 DoF, every controller scored
# frozen on the first 50 test targets by the paper's reach rules. Each agent learns once per
# seed up to its largest budget; after the budgets are scored, a bisection (search_steps rounds)
# between the last budget under 95 % reached and the first over it finds each seed's budget to
# 95 % (budget_to_goal.csv: mean and SD over the seeds). docs/rl.md says what each side is given.
#
# Cost, estimated from single runs here (not yet run as a whole): SAC + HER ~5 ms CPU per env
# step (2e4 steps at 6 DoF: ~100 CPU s), TQC + HER about twice that, the per-joint agent ~6 ms,
# PPO ~0.35 ms; an unlearned snapshot's scoring 25-50 CPU s (50 timeouts of 1000 cycles).
name: rl_vs_snn_her
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: dreach}
evaluation: {learning: frozen, baseline: true, targets: 50}
runs: {seeds: [0, 1, 2]}
output: {dir: results/rl_vs_snn_her, steps_csv: false, plots: false}
comparison:
  dof: [1, 3, 6]
  snn_train_targets: [1, 3, 10]
  seeds: [0, 1, 2]
  workers: 0
  goal_reached_pct: 95
  agents:
    # defaults of dreach.agents.learn.DEFAULTS (docs/rl.md: where they come from)
    - {kind: sac_her, budgets: [1000, 3000, 10000, 30000], search_steps: 3}
    - {kind: tqc_her, budgets: [1000, 3000, 10000, 30000], search_steps: 3}
    - {kind: sac_her_joint, budgets: [1000, 3000, 10000], search_steps: 3}
    - {kind: ppo, budgets: [10000, 100000, 300000, 1000000], search_steps: 2}

# The spiking network beside the strongest agents set up as an RL practitioner would: SAC and TQC
# with hindsight experience replay on the goal view of the env (whole arm), SAC + HER as one
# shared per-joint policy (the network's information structure), and PPO on normalised
# observations; the IK controller beside them. UR5 with 1, 3 and 6 DoF, every controller scored
# frozen on the first 50 test targets by the paper's reach rules. Each agent learns once per
# seed up to its largest budget; after the budgets are scored, a bisection (search_steps rounds)
# between the last budget under 95 % reached and the first over it finds each seed's budget to
# 95 % (budget_to_goal.csv: mean and SD over the seeds). docs/rl.md says what each side is given.
#
# Cost, estimated before the run from single runs here (CPU seconds, a 2-core machine shared
# with other jobs): SAC + HER ~5 ms per env step (2e4 steps at 6 DoF: 80-180 CPU s), TQC + HER
# about three times that (2e4: 300 CPU s), the per-joint agent ~6 ms (5000: 25-33 CPU s); an
# unlearned snapshot's scoring 25-50 CPU s (50 timeouts of 1000 cycles). The budgets are trimmed
# to the brackets measured before (6 DoF: SAC + HER 1.5e4-2e4, per-joint 4375-5000; 1 DoF SAC + HER
# at 95 % by 3000): each grid's largest budget is one the agent was seen to reach 95 % at, or
# above it; an agent that does not reach 95 % at its largest budget is reported as not reached
# there, never as "none within budget" (that needs >= 1e6 steps or 3 h of CPU). About 1.9 h of
# CPU in all (SNN and IK ~3 min), PPO at 6 DoF (10^6 steps a seed, ~0.35 ms a step) another
# ~0.4 h; two worker processes.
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
  snn_presets: [dreach, graded_precise]   # the paper's reproduction and the default network
  seeds: [0, 1, 2]
  workers: 0
  goal_reached_pct: 95
  agents:
    # defaults of dreach.agents.learn.DEFAULTS (docs/rl.md: where they come from)
    - {kind: sac_her, dof: [1], budgets: [1000, 3000, 10000], search_steps: 3}
    - {kind: sac_her, dof: [3], budgets: [3000, 10000, 20000], search_steps: 3}
    - {kind: sac_her, dof: [6], budgets: [10000, 20000], search_steps: 3}
    - {kind: tqc_her, dof: [6], budgets: [10000, 20000], search_steps: 3}
    - {kind: td3_her, dof: [6], budgets: [10000, 20000, 30000], search_steps: 3}
    - {kind: sac_her_joint, dof: [1, 3], budgets: [1000, 2500, 5000], search_steps: 3}
    - {kind: sac_her_joint, dof: [6], budgets: [2500, 5000], search_steps: 3}
    - {kind: td3_her_joint, dof: [6], budgets: [2500, 5000, 10000], search_steps: 3}
    - {kind: ppo, dof: [6], budgets: [100000, 1000000], search_steps: 2}

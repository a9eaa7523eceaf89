# experiments/adapt_rl.yaml cut down to run in a few minutes (CI, a first look): the UR5 with two
# driven joints learns towards 4 targets, then joint 1's motor runs backwards for 6 targets, then
# the arm is nominal again for 4 (targets time out after 300 cycles). Beside the network (online
# and frozen from the change) and the IK controller, SAC + HER and PPO learn on the nominal arm for
# a small budget and are driven through the same schedule, frozen and learning online from the
# change on. The agents barely learn at these budgets: this tests the pipeline, it does not
# measure adaptation.
name: adapt_rl_small
robot: {kind: ur5, dof: 2}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: graded}
schedule:
  - {name: learn, reward: towards, targets: 4}
  - {name: reverse, reward: towards, targets: 6, perturb: [{kind: reverse, joints: [1], scope: phase}]}
  - {name: nominal, reward: towards, targets: 4}
metrics: {timeout_steps: 300}
evaluation: {baseline: true, targets: 2}
runs: {seeds: [0]}
agents:
  - {kind: sac_her, budget_steps: 1500}
  - {kind: ppo, budget_steps: 16384}
output: {dir: results/adapt_rl_small, steps_csv: false, plots: false}

# experiments/adapt.yaml with RL agents beside the network (docs/adaptation.md): the same UR5, six
# joints, preset graded_precise, schedule, targets, changes and seeds. Each agent learns on the
# nominal arm first (SAC + HER 2*10^4 environment steps, PPO 3*10^5, the per-joint SAC + HER 5000:
# the budgets at which each reaches the test targets, docs/rl.md), then is driven through the
# schedule frozen and, SAC + HER and PPO, learning online from the first change on (SB3's learn
# continued on the schedule's arm). Every controller on seeds 0-2; the network's rows are
# experiments/adapt.yaml's (a run's rows do not depend on its batch-mates). The agents' online
# learning costs ~10^5 gradient steps per agent and seed (SAC + HER ~13 CPU min a seed).
name: adapt_rl
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: graded_precise}
schedule:
  - {name: learn, reward: towards, targets: 30}
  - {name: reverse, reward: towards, targets: 30, perturb: [{kind: reverse, joints: [2], scope: phase}]}
  - {name: after-reverse, reward: towards, targets: 20}
  - {name: gain-0.5, reward: towards, targets: 30, perturb: [{kind: gain, joints: [3], value: 0.5, scope: phase}]}
  - {name: after-gain-0.5, reward: towards, targets: 20}
  - {name: gain-2, reward: towards, targets: 30, perturb: [{kind: gain, joints: [3], value: 2, scope: phase}]}
  - {name: after-gain-2, reward: towards, targets: 20}
  - {name: offset, reward: towards, targets: 30, perturb: [{kind: offset, joints: [1], value: 10, scope: phase}]}
  - {name: after-offset, reward: towards, targets: 20}
  - {name: noise, reward: towards, targets: 30, perturb: [{kind: noise, joints: [0, 1, 2, 3, 4, 5], value: 1, scope: phase}]}
  - {name: after-noise, reward: towards, targets: 20}
  - {name: delay, reward: towards, targets: 30, perturb: [{kind: delay, joints: [4], value: 2, scope: phase}]}
  - {name: after-delay, reward: towards, targets: 20}
  - {name: lock, reward: towards, targets: 30, perturb: [{kind: lock, joints: [5], scope: phase}]}
  - {name: after-lock, reward: towards, targets: 20}
evaluation: {baseline: true, targets: 10}
runs: {seeds: [0, 1, 2]}
agents:
  - {kind: sac_her, budget_steps: 20000}
  - {kind: ppo, budget_steps: 300000}
  - {kind: sac_her_joint, budget_steps: 5000, modes: [frozen]}
output: {dir: results/adapt_rl, steps_csv: false}

# Paper Fig. 9 with the paper's parameters exactly as printed (b = 0): one DoF learns towards targets, executes without dopamine, learns away, then
# learns towards again -- the reward function switched on the fly, the network never rebuilt.
name: four_phase_paper
robot: {kind: ur5, dof: 1}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: paper}
schedule:
  - {name: "1-learn-towards", reward: towards, targets: 10}
  - {name: "2-execute", reward: none, goal: towards, targets: 10}
  - {name: "3-learn-away", reward: away, targets: 10}
  - {name: "4-learn-towards", reward: towards, targets: 10}
evaluation: {baseline: false, targets: 10}
runs: {seeds: [0]}
output: {dir: results/four_phase_paper}

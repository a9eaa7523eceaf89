# The four phases of paper Fig. 9 (experiments/four_phase.yaml) with preset graded, seeds 0-3
# (docs/precision.md).
name: four_phase_graded
robot: {kind: ur5, dof: 1}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: graded}
schedule:
  - {name: "1-learn-towards", reward: towards, targets: 10}
  - {name: "2-execute", reward: none, goal: towards, targets: 10}
  - {name: "3-learn-away", reward: away, targets: 10}
  - {name: "4-learn-towards", reward: towards, targets: 10}
evaluation: {baseline: false, targets: 10}
runs: {seeds: [0, 1, 2, 3]}
output: {dir: results/four_phase_graded}

# experiments/adapt.yaml cut down to run in about a minute (CI, a first look): the UR5 with two
# driven joints learns towards 4 targets, then joint 1's motor runs backwards for 6 targets, then
# the arm is nominal again for 4. `dreach run` runs beside the online network the network frozen
# from the change on and the IK controller on the same schedule, and writes adaptation.csv.
name: adapt_small
robot: {kind: ur5, dof: 2}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: graded}
schedule:
  - {name: learn, reward: towards, targets: 4}
  - {name: reverse, reward: towards, targets: 6, perturb: [{kind: reverse, joints: [1], scope: phase}]}
  - {name: nominal, reward: towards, targets: 4}
evaluation: {baseline: true, targets: 2}
runs: {seeds: [0]}
output: {dir: results/adapt_small, steps_csv: false, plots: false}

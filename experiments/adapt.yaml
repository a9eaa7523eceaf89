# The arm changes, the network adapts (docs/adaptation.md): the UR5 with all six joints driven
# learns towards 30 targets, then meets one change of the arm per phase, each for 30 targets and
# each followed by 20 targets on the nominal arm again (scope: phase). Beside the network learning
# online, `dreach run` runs the network frozen from the first change on and the IK controller with
# the nominal model, through the same changes; adaptation.csv holds the metrics of adaptation.
# Preset graded_precise (the default): as fast as graded through every change, 1 mm EE before
# each change where graded leaves 5 mm (docs/adaptation.md).
name: adapt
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
output: {dir: results/adapt, steps_csv: false}

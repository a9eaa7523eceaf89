# Gain 2, close up (docs/adaptation.md, "Gain 2"): the UR5 with six joints learns towards 30
# targets, then joint 3 moves twice the commanded angle for 30 more (the rest of the run), its
# steps recorded (dopamine, spike counts and the four pathways' mean weights per joint and cycle).
# The settings docs/adaptation.md compares are one field each on top of this spec, e.g.
# network: {preset: graded_precise, graded_state: {learning_floor: 0.0}}  or  {full_deg: 60}  or
# network: {preset: graded_precise, synapse: {w_max: 300}}. `dreach train` runs the network learning
# online alone (the rows of docs/adaptation.md); `dreach run` adds the frozen network and the IK
# controller.
name: adapt_gain2
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: graded_precise}
schedule:
  - {name: learn, reward: towards, targets: 30}
  - {name: gain-2, reward: towards, targets: 30, perturb: [{kind: gain, joints: [3], value: 2}]}
evaluation: {baseline: false, targets: 1}
runs: {seeds: [0, 1, 2]}
output: {dir: results/adapt_gain2, steps_csv: true, plots: false}

# Paper Fig. 9's panels across a change of the arm (docs/adaptation.md): the UR5 with all six
# joints driven learns towards 10 targets, then joint 0's motor runs backwards for 10 targets,
# then the arm is nominal again for 10. fig9_joint0.png shows joint 0's angle and target, the
# four pathways' mean weights, its distance and dopamine, the phases marked.
name: adapt_fig9
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: graded}
schedule:
  - {name: learn, reward: towards, targets: 10}
  - {name: reverse-joint-0, reward: towards, targets: 10, perturb: [{kind: reverse, joints: [0], scope: phase}]}
  - {name: nominal, reward: towards, targets: 10}
evaluation: {baseline: false, targets: 2}
runs: {seeds: [0]}
output: {dir: results/adapt_fig9}

# A longer link (docs/adaptation.md): the UR5 with all six joints driven learns towards 10 targets,
# then its upper arm (the link after joint 1, shoulder to elbow) is 1.2 x its length for 20
# targets, then nominal again for 10. The dataset's joint targets stay, so the networks and the
# IK controller reach the same angles; the end-effector error shows what the change costs.
name: adapt_link
robot: {kind: ur5, dof: 6}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: graded}
schedule:
  - {name: learn, reward: towards, targets: 10}
  - {name: link-1.2, reward: towards, targets: 20, perturb: [{kind: link, joints: [1], value: 1.2, scope: phase}]}
  - {name: nominal, reward: towards, targets: 10}
evaluation: {baseline: true, targets: 2}
runs: {seeds: [0]}
output: {dir: results/adapt_link, steps_csv: false}

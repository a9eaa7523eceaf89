# The quickstart with preset dreach, the paper's model (the one that reproduces Figs. 8 and 9): the
# paper's values except the dopamine baseline b = 0.05 (with the paper's b = 0 nothing is unlearned)
# and a graded, gentler reward (docs/presets.md, docs/fig8_analysis.md). Its joints end a few degrees
# from the targets; the quickstart itself uses graded_precise, the preset to use.
name: quickstart_dreach
robot:
  kind: ur5
  dof: 6
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network:
  preset: dreach
schedule:
  - {reward: towards, targets: 3}
evaluation: {learning: frozen, targets: 25, baseline: true}
runs:
  seeds: [0]
output:
  dir: results/quickstart_dreach

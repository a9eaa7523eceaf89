# A short copy of four_phase.yaml (paper Fig. 9) that runs in under a minute on NEST: the same four
# phases (learn towards, execute without dopamine, learn away, learn towards again) and a frozen
# test, on 1 DoF with 2 targets per phase and short reach rules. The backend parity test runs it on
# the numba engine and on NEST and demands the same rows.
name: four_phase_short
robot: {kind: ur5, dof: 1}
dataset:
  train: {n: 100, seed: 1, path: ../data/ur5_train.csv}
  test: {n: 100, seed: 2, path: ../data/ur5_test.csv}
network: {preset: dreach}
schedule:
  - {name: "1-learn-towards", reward: towards, targets: 2}
  - {name: "2-execute", reward: none, goal: towards, targets: 2}
  - {name: "3-learn-away", reward: away, targets: 2}
  - {name: "4-learn-towards", reward: towards, targets: 2}
metrics: {hold_steps: 10, miss_reset_steps: 5, timeout_steps: 120}
evaluation: {baseline: false, targets: 2}
runs: {seeds: [0]}
output: {dir: results/four_phase_short, plots: false}

name: tiny
robot: {kind: ur5, name: null, path: null, tool_link: null, joints: null, dof: 1,
  stepping: kinematic, max_speed_deg_s: 180.0, gui: false}
dataset:
  train: {n: 100, seed: 1, path: /work/wt-34/data/ur5_train.csv}
  test: {n: 100, seed: 2, path: /work/wt-34/data/ur5_test.csv}
  position_box_m: null
  orientation: paper
  orientation_range_rad: 0.6
  ik: {pos_tol_m: 1.0e-05, rot_tol_rad: 1.0e-05, restarts: 30, max_iters: 200}
network:
  backend: numba
  preset: dreach
  resolution_ms: 0.1
  step_ms: 150.0
  gain_deg_per_spike: 0.005
  populations: {sensory: 20, action: 20, reward: 10}
  sensory_neuron: {e_l_mv: -70.0, c_m_pf: 100.0, tau_m_ms: 10.0, t_ref_ms: 2.0, v_th_mv: -55.0,
    v_reset_mv: -70.0, tau_syn_ex_ms: 2.0, tau_syn_in_ms: 2.0, i_e_pa: 0.0}
  action_neuron: {e_l_mv: -70.0, c_m_pf: 50.0, tau_m_ms: 50.0, t_ref_ms: 2.0, v_th_mv: -55.0,
    v_reset_mv: -70.0, tau_syn_ex_ms: 2.0, tau_syn_in_ms: 2.0, i_e_pa: 0.0}
  reward_neuron: {e_l_mv: -70.0, c_m_pf: 50.0, tau_m_ms: 50.0, t_ref_ms: 2.0, v_th_mv: -55.0,
    v_reset_mv: -70.0, tau_syn_ex_ms: 2.0, tau_syn_in_ms: 2.0, i_e_pa: 0.0}
  synapse: {w_min: 10.0, w_max: 1000.0, a_plus: 1.2, a_minus: 1.1, tau_plus_ms: 20.0,
    tau_minus_ms: 20.0, tau_c_ms: 150.0, tau_n_ms: 10.0, b: 0.05, delay_ms: 1.0, w_init_min: 10.0,
    w_init_max: 40.0}
  wta_weight_pa: -30.0
  state_drive: {rate_hz: 2000.0, weight_pa: 50.0}
  graded_state: null
  reward_drive: {rate_hz: 300.0, weight_pa: 60.0}
  exploration: {rate_hz: 2000.0, weight_pa: 30.0}
  subtract: {angle_min_deg: -360.0, angle_max_deg: 360.0, t_min_ms: 10.0, t_cod_ms: 100.0,
    t_syn_ms: 1.0, t_neu_ms: 0.1, v_t_mv: 10.0}
loop: {reward_scale_deg: 3.0, rest_after_hold_steps: 50}
schedule:
- {reward: towards, goal: null, targets: 3, steps: null, name: null}
metrics: {reach_deg: 20.0, away_deg: 120.0, hold_steps: 3, miss_reset_steps: 2, timeout_steps: 40}
evaluation: {learning: frozen, targets: 3, baseline: true}
sweep: null
runs:
  seeds: [5]
output: {dir: results/default, steps_csv: true, plots: false, checkpoint_s: 0.0}

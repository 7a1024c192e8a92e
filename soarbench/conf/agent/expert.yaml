# Reference policy: the scripted thermalling policy (docs/physics.md section 6).
# Every AgentConfig field, as in soarbench.agents.AGENT_PRESETS (tests keep them equal).
name: expert
kind: expert
selection: epsilon
rollout: none
gp_kind: exact
alpha: 0.5
gamma: 0.9
lam: 0.8
epsilon: 0.01
tau_steps: 100.0
time_clock: episode
gamma_r: 0.5
gamma_thres: 0.2
level_gain: joint
sparse_budget: 1000
beta_tol: null
sparse_score: loo
params:
  capture_radius_m: 45.0
  circle_bank_deg: 45.0
  steer_gain: 1.0
  gamma_base_deg: -2.0
  gamma_per_mps_deg: 3.0
  v_ref_mps: 12.5

# Pinned config of the sparse_egp golden trajectory (tests/test_golden.py).
# The sparse GP with a budget of 30 points, so that the novelty test and the deletion of
# points both act within the 3 episodes.
# Every schema field is listed (a test checks it), so the golden run does not follow the
# package defaults when they change; the runtime keys (runs_dir, force) are
# set by the test. A field added to the schema later is added here with the value that
# keeps the old behaviour. Changing a value changes the run: regenerate the golden files
# (python -m tests.golden.regenerate) and say why in the commit.
seed: 0
blas_threads: 1  # hashed when not 1: more BLAS threads round differently
agent:
  name: sparse_egp
  kind: gp_sarsa
  selection: energy
  rollout: full
  gp_kind: sparse
  alpha: 0.5
  gamma: 0.9
  lam: 0.8
  epsilon: 0.01
  tau_steps: 100.0
  time_clock: episode
  gamma_r: 0.5
  gamma_thres: 0.2
  level_gain: joint
  sparse_budget: 30
  beta_tol: null
  sparse_score: loo
  info_scale: 1.0  # added later; 1.0 is its neutral value
  action: null  # added later (constant policies only); null is its neutral value
  sb3: null  # added later (deep-RL baselines only); null is its neutral value
  params: {}
experiment:
  name: golden
  episodes: 3
  max_steps: 40
thermal:
  kind: toroidal
  w_core_mps: 3.0
  radius_m: 100.0
  k: 100.0
  centre_x_m: 150.0
  centre_y_m: 150.0
  centre_alt_m: 150.0
airframe:
  name: sbxc
  cd0: 0.012
  wing_area_m2: 0.95677
  aspect_ratio: 19.54
  oswald: 0.85
  mass_kg: 5.44
  n_max: 2.0
  n_min: 0.0
  cl_max: 1.2
  max_roll_rate_dps: 30.0
  max_bank_deg: 60.0
  max_climb_angle_deg: 50.0
  stall_speed_mps: 9.54
  max_airspeed_mps: 36.6
env:
  box_m: 300.0
  dt_s: 1.0
  substep_s: 0.05
  roll_rate_cmd_dps: 30.0
  pitch_rate_cmd_dps: 2.5
  bank_limit_deg: 45.0
  gamma_limit_deg: 50.0
  stall_guard: true
  rho_kgpm3: 1.225
  g_mps2: 9.81
  start_xy_min_m: 20.0
  start_xy_max_m: 280.0
  start_alt_min_m: 50.0
  start_alt_max_m: 250.0
  start_airspeed_mps: 15.0
  stall_penalty_frac: 0.25
  crash_penalty_mult: 2.0
gp:
  name: fitted
  length_scales:
  - 64.72480594190286
  - 0.31473098668105975
  - 5.254954163997159
  - 3.443833788567814
  - 2.434914041525949
  signal_var: 516740.5830734788
  noise_var: 100000.0
  prior_mean: 0.0  # added later, neutral
  box_lo: null  # added later, neutral (the state box)
  box_hi: null  # added later, neutral
  periodic: images
  check_every: 0

# Sparse eGP-SARSA(lambda): 1000 basis vectors, beta_tol = sigma_n^2 (paper section 6.2).
# Every AgentConfig field, as in soarbench.agents.AGENT_PRESETS (tests keep them equal).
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
sparse_budget: 1000
beta_tol: null
sparse_score: loo
params: {}

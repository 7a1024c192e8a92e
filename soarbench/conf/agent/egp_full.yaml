# eGP-SARSA(lambda) with full rollout (paper sections 4-5): energy-weighted exploration.
# Every AgentConfig field, as in soarbench.agents.AGENT_PRESETS (tests keep them equal).
name: egp_full
kind: gp_sarsa
selection: energy
rollout: full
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
params: {}

# GP-SARSA(lambda) with epsilon-greedy exploration, epsilon = 0.01 (paper section 8).
name: epsilon_greedy
selection: epsilon
rollout: none

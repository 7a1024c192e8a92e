# eGP-SARSA(lambda) with the greedy one-path look-ahead of paper eq. 20.
name: egp_greedy
rollout: greedy

# A smoke test: 2 episodes of at most 30 steps.
name: quick
episodes: 2
max_steps: 30

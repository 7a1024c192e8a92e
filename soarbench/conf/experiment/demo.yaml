# The main job of `make run`: 5 episodes of at most 150 steps (a few minutes for 10 runs).
name: demo
episodes: 5
max_steps: 150

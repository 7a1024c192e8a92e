# The main job of `make run`: 10 episodes of at most 150 steps (a few minutes for 10 runs).
name: demo
episodes: 10
max_steps: 150

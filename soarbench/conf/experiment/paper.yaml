# The paper's protocol (section 8): 50 episodes per trial.
name: paper
episodes: 50
max_steps: 500

# The paper's protocol (section 8): 50 episodes per trial, the schema's ExperimentConfig defaults.
name: paper

# Deep-RL baseline: stable-baselines3 DQN, MlpPolicy, SB3's default hyperparameters (untuned),
# one env, VecNormalize on observations and rewards; settings in agent.sb3 (config.SB3Config).
name: dqn
kind: dqn
selection: epsilon
rollout: none
sb3:
  total_steps: 100000  # about 3.5 min of one core here (README, sizing make baselines)

# Deep-RL baseline: stable-baselines3 PPO, MlpPolicy, SB3's default hyperparameters (untuned),
# one env, VecNormalize on observations and rewards; settings in agent.sb3 (config.SB3Config).
name: ppo
kind: ppo
selection: epsilon
rollout: none
sb3: {}

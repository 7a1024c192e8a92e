# Reference policy: one fixed action at every step; choose it with agent.action=K (0..8 =
# 3 * roll_index + pitch_index). The constant_* presets name the meaningful ones.
name: constant
kind: constant
selection: epsilon
rollout: none

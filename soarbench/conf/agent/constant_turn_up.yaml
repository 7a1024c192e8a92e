# Reference policy: roll right and pitch up at every step (action 8): a 45-degree-bank circle
# (the bank saturates) with the nose held up, wherever it starts.
name: constant_turn_up
kind: constant
selection: epsilon
rollout: none
action: 8

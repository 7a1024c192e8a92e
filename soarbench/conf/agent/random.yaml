# Reference policy: uniform over the 9 actions (a floor any learner should beat).
name: random
kind: random
selection: epsilon
rollout: none

# Reference policy: straight with a pitch-up command at every step (action 5), trading speed for
# height until the stall guard holds it near stall speed.
name: constant_straight_up
kind: constant
selection: epsilon
rollout: none
action: 5

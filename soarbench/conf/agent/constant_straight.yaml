# Reference policy: fly straight (action 4: no roll, no pitch command). Heading at the centre
# from every start, it crosses the core once and leaves through a side.
name: constant_straight
kind: constant
selection: epsilon
rollout: none
action: 4

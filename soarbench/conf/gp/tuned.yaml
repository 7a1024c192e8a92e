# The protocol's GP (the default), chosen by the fair test (docs/tuning/fair_test.md):
# the kernel of round 4 of paper 3.1's fixed-point iteration (conf/gp/round4.yaml, the last round:
# the iteration did not converge, docs/tuning/fixed_point.md) with sigma_n^2 at 10 x that fit's
# 293.0, the multiple the five learners' equal-budget searches chose by best mean rank
# (protocol (a), fair_test_plan.md amendment 2). gp=round4 is the same kernel at the fitted noise.
name: tuned
length_scales:
- 19.838313304887542
- 0.5687229769813935
- 3.138968913287476
- 13.136821218438198
- 3.9724804300809575
signal_var: 349506.1472845165
noise_var: 2930.1585969019425

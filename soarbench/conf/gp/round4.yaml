# Fixed-point round 4 of paper 3.1 (docs/tuning/fixed_point.md): NOT converged; the GP of the fair test's sweeps (fair_test_plan.md, amendment).
# Fitted by: soarbench fit-hypers runs/tune_fixed_point/round3/paper-5agents-69c3b851/0 runs/tune_fixed_point/round3/paper-5agents-69c3b851/1 runs/tune_fixed_point/round3/paper-5agents-69c3b851/2 runs/tune_fixed_point/round3/paper-5agents-69c3b851/3 runs/tune_fixed_point/round3/paper-5agents-69c3b851/4 --n-starts 5 --seed 0
# Run 0aaafc1e58ae (egp_full, seed 1000, 1563 points), commit 32e9e52b0941426af6839916a42ce3f3841948f3
# Run b3b0ccb33bd4 (igp_full, seed 1000, 2187 points), commit 32e9e52b0941426af6839916a42ce3f3841948f3
# Run 3b54fd45f428 (egp_greedy, seed 1000, 1877 points), commit 32e9e52b0941426af6839916a42ce3f3841948f3
# Run 7e2b5fcdb8d7 (sparse_egp, seed 1000, 992 points), commit 32e9e52b0941426af6839916a42ce3f3841948f3
# Run db138b55daea (epsilon_greedy, seed 1000, 3378 points), commit 32e9e52b0941426af6839916a42ce3f3841948f3
# NLML 55784.1 (summed over 5 training set(s), 9997 points)
name: round4
length_scales:
- 19.838313304887542
- 0.5687229769813935
- 3.138968913287476
- 13.136821218438198
- 3.9724804300809575
signal_var: 349506.1472845165
noise_var: 293.01585969019425

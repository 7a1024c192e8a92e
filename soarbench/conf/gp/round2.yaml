# Fixed-point round 2 of paper 3.1 (docs/tuning/fixed_point.md): NOT converged, not the protocol's set.
# Fitted by: soarbench fit-hypers runs/tune_fixed_point/round1/paper-5agents-39876598/0 runs/tune_fixed_point/round1/paper-5agents-39876598/1 runs/tune_fixed_point/round1/paper-5agents-39876598/2 runs/tune_fixed_point/round1/paper-5agents-39876598/3 runs/tune_fixed_point/round1/paper-5agents-39876598/4 --n-starts 2 --seed 0
# Run 4516843d2740 (egp_full, seed 1000, 2462 points), commit 8988c7f134b03dfebf118f4b05534d2b48ecb548
# Run 9d514d20eee3 (igp_full, seed 1000, 2051 points), commit 8988c7f134b03dfebf118f4b05534d2b48ecb548
# Run c551cd7cda05 (egp_greedy, seed 1000, 1397 points), commit 8988c7f134b03dfebf118f4b05534d2b48ecb548
# Run 4b1605a236c5 (sparse_egp, seed 1000, 1000 points), commit 8988c7f134b03dfebf118f4b05534d2b48ecb548
# Run c8557d47de16 (epsilon_greedy, seed 1000, 1475 points), commit 8988c7f134b03dfebf118f4b05534d2b48ecb548
# NLML 36949 (summed over 5 training set(s), 8385 points)
name: round2
length_scales: [104.34949469143476, 0.739312542873724, 5.153642736390233, 9.18931543062185, 6.953451165514769]
signal_var: 93323.70699837364
noise_var: 174.04873824412934

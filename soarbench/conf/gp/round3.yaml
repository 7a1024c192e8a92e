# Fixed-point round 3 of paper 3.1 (docs/tuning/fixed_point.md): NOT converged, not the protocol's set.
# Fitted by: soarbench fit-hypers runs/tune_fixed_point/round2/paper-5agents-28f1e6ef/0 runs/tune_fixed_point/round2/paper-5agents-28f1e6ef/1 runs/tune_fixed_point/round2/paper-5agents-28f1e6ef/2 runs/tune_fixed_point/round2/paper-5agents-28f1e6ef/3 runs/tune_fixed_point/round2/paper-5agents-28f1e6ef/4 --n-starts 2 --seed 0
# Run fe91e9b8be70 (egp_full, seed 1000, 832 points), commit 8988c7f134b03dfebf118f4b05534d2b48ecb548
# Run fe3facc34029 (igp_full, seed 1000, 1322 points), commit 8988c7f134b03dfebf118f4b05534d2b48ecb548
# Run cbbdbbc417f3 (egp_greedy, seed 1000, 1400 points), commit 8988c7f134b03dfebf118f4b05534d2b48ecb548
# Run 3972099a50ea (sparse_egp, seed 1000, 465 points), commit 8988c7f134b03dfebf118f4b05534d2b48ecb548
# Run 95cd4bb3e1f9 (epsilon_greedy, seed 1000, 3932 points), commit 8988c7f134b03dfebf118f4b05534d2b48ecb548
# NLML 43315.6 (summed over 5 training set(s), 7951 points)
name: round3
length_scales: [83.11625404614347, 0.4680308740402524, 3.5682063069862946, 2.404803809146376, 2.5927681535371905]
signal_var: 350345.86846237443
noise_var: 556.0183417335276

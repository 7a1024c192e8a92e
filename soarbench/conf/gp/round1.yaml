# Fixed-point round 1 of paper 3.1 (docs/tuning/fixed_point.md): NOT converged, not the protocol's set.
# Fitted by: soarbench fit-hypers runs/tune_fixed_point/round0/paper-5agents-9c1f5174/0 runs/tune_fixed_point/round0/paper-5agents-9c1f5174/1 runs/tune_fixed_point/round0/paper-5agents-9c1f5174/2 runs/tune_fixed_point/round0/paper-5agents-9c1f5174/3 runs/tune_fixed_point/round0/paper-5agents-9c1f5174/4 --n-starts 2 --seed 0
# Run 50402a0d2e4e (egp_full, seed 1000, 3014 points), commit 21173a080a7062c300fb713a9877d6fc282aaf3d
# Run c55612082fbf (igp_full, seed 1000, 1242 points), commit 21173a080a7062c300fb713a9877d6fc282aaf3d
# Run 935d544b115d (egp_greedy, seed 1000, 1985 points), commit 21173a080a7062c300fb713a9877d6fc282aaf3d
# Run bea21310f2fd (sparse_egp, seed 1000, 330 points), commit 21173a080a7062c300fb713a9877d6fc282aaf3d
# Run b7c5539849ed (epsilon_greedy, seed 1000, 1335 points), commit 21173a080a7062c300fb713a9877d6fc282aaf3d
# NLML 44779.2 (summed over 5 training set(s), 7906 points)
name: round1
length_scales: [69.30470240151632, 0.29090256160215694, 2.8687656702120115, 0.1172362353861582, 2.7828670584955555]
signal_var: 132915.20208675717
noise_var: 237.1216842620394

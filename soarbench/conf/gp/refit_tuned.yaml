# The fair test's refit after tuning (docs/tuning/fair_test.md): the two tuned learners' seed-1000 trials, pooled. Reported, not used by a run.
# Fitted by: soarbench fit-hypers runs/fair/tune/paper-egp_full-a1416fb6/3 runs/fair/tune/paper-epsilon_greedy-95f9a081/6 --n-starts 2 --seed 0
# Run 7c4c3ad53e77 (egp_full, seed 1000, 1357 points), commit 055c6fd6059292faa93c9f2319d1a8cf906aa576
# Run 9ade6135378b (epsilon_greedy, seed 1000, 2059 points), commit 055c6fd6059292faa93c9f2319d1a8cf906aa576
# NLML 19948.2 (summed over 2 training set(s), 3416 points)
name: refit_tuned
length_scales:
- 23.77270136681268
- 0.5486090048795638
- 2.8440167925191338
- 25.283057024313386
- 4.127792207541098
signal_var: 410285.34932369663
noise_var: 647.3112244741767

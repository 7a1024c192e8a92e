# Still air: no thermal (for glide tests and baselines).
kind: none
w_core_mps: 0.0

# Sparse eGP-SARSA(lambda): Csato-Opper sparse GP with a 1000-point budget (paper section 6.2).
name: sparse_egp
gp_kind: sparse

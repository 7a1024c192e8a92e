# iGP-SARSA(lambda) with full look-ahead (paper eq. 15): time-weighted exploration, tau = 100.
name: igp_full
selection: time

# egp_full's zero-information twin: the same look-ahead is computed and logged (info_value,
# info_action), but its weight is forced to zero, so the choice is greedy on Qbar. Paired by seed
# with egp_full, it isolates what the information term does.
name: egp_full_noinfo
info_scale: 0.0

# Starting guesses (docs/design.md section 2, DECISION) until `soarbench fit-hypers` replaces them.
# Order: r_therm (m), psi_therm (rad), V_a (m/s), roll_cmd, pitch_cmd.
name: default
length_scales: [25.0, 0.8, 3.0, 0.8, 0.8]
signal_var: 1.0e6
noise_var: 900.0
periodic: images
check_every: 0

# RnR SBXC, the paper's Appendix Table 3.
name: sbxc
cd0: 0.012
wing_area_m2: 0.95677
aspect_ratio: 19.54
oswald: 0.85
mass_kg: 5.44
n_max: 2.0
n_min: 0.0
cl_max: 1.2
max_roll_rate_dps: 30.0
max_bank_deg: 60.0
max_climb_angle_deg: 50.0
stall_speed_mps: 9.54
max_airspeed_mps: 36.6

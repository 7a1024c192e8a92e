# Toroidal thermal of Lawrance & Sukkarieh (2011), the paper's section 7.1 values.
kind: toroidal
w_core_mps: 3.0
radius_m: 100.0
k: 100.0
centre_x_m: 150.0
centre_y_m: 150.0
centre_alt_m: 150.0

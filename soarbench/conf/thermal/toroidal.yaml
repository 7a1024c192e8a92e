# Toroidal thermal of Lawrance & Sukkarieh (2011) with the paper's section 7.1 values: the
# schema's ThermalConfig defaults (soarbench/config.py) are this thermal, their only home.
{}

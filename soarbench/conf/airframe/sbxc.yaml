# RnR SBXC, the paper's Appendix Table 3: the schema's AirframeConfig defaults
# (soarbench/config.py, one field per table row with its unit), their only home.
name: sbxc

# Reference policy: the scripted thermalling pilot (soarbench/agents/expert.py). Its constants
# live here and only here (checked by soarbench.build.check: all six, finite, signs).
name: expert
kind: expert
selection: epsilon
rollout: none
params:
  capture_radius_m: 45.0  # inside this radius of the centre, circle; outside, steer to it
  circle_bank_deg: 45.0  # bank while circling (positive: to the right)
  steer_gain: 1.0  # target bank per radian of bearing to the centre
  gamma_base_deg: -2.0  # flight-path angle held at v_ref_mps
  gamma_per_mps_deg: 3.0  # flight-path angle per m/s above v_ref_mps (trades speed for height)
  v_ref_mps: 12.5  # reference airspeed

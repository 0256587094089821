# crawlerd configuration: the simulated paper vehicle (Table 1) on the embedded virtual bus.
# Units are in the key names. Defaults are the paper's values.
vehicle:
  tread_m: 0.34           # T, between track centre lines
  track_length_m: 0.55    # L, contact length
  track_width_m: 0.08     # b
loop:
  rate_hz: 1000           # the paper's 1 ms control period
controller:
  kind: proposed          # proposed | conventional | fixed-icr | pure-pursuit
  gains:                  # eq. 15; or {time_constant_s, damping, natural_frequency_radps,
    kx: 1.0               #            nominal_speed_mps}
    ky: 1.0
    ktheta: 0.81          # the paper's value: damping 0.405 by ζ = K_θ/(2√K_y), not 0.9
  filter_cutoff_hz: 10    # low-pass on the observed motion before eq. 6 (§4.3)
  hold_min_omega_radps: 0.01       # below this yaw rate eq. 6 is not evaluated: model held
  hold_min_curvature_per_m: 0.02   # ... nor below this yaw rate per m/s of track speed
  fixed_icr:
    identified_on: loose_sand      # soil the fixed-icr baseline's model was identified on
limits:
  max_speed_mps: 1.5      # belt speed
  max_accel_mps2: 3.0     # belt acceleration

# crawlerd in the systemd-nspawn test (make systemd-test), bound to /etc/crawlerd/crawlerd.yaml:
# default.yaml on udp_multicast, which the container's private network confines to lo.
# Units are in the key names. Defaults are the paper's values.
vehicle:
  tread_m: 0.34           # T, between track centre lines
  track_length_m: 0.55    # L, contact length
  track_width_m: 0.08     # b
loop:
  rate_hz: 1000           # the paper's 1 ms control period
  realtime_priority: 50   # SCHED_FIFO for the loop thread, as the shipped default.yaml
controller:
  kind: proposed          # proposed | proposed-ff | conventional | fixed-icr | pure-pursuit | rover-pivot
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
can:                      # python-can settings
  interface: udp_multicast
  channel: 239.74.163.2
  bitrate: 1000000
drives:                   # CANopen CiA 402, profile velocity mode
  protocol: canopen
  left_node_id: 1
  right_node_id: 2
  counts_per_rev: 4096    # encoder counts per motor revolution
  gear_ratio: 20.0        # motor revolutions per sprocket revolution
  sprocket_radius_m: 0.06
  invert_left: false      # true where the motor is mounted mirrored
  invert_right: false
  bring_up_timeout_s: 10.0
  heartbeat:
    daemon_node_id: 127
    producer_period_s: 0.01    # the daemon's heartbeat
    consumer_timeout_s: 0.5    # loose: this test is about systemd, on a busy shared machine
    drive_period_s: 0.1
  ramps:
    accel_mps2: 4.0
    decel_mps2: 4.0
    quick_stop_decel_mps2: 6.0
mavlink:
  connection: udpin:127.0.0.1:14550   # pymavlink connection string
  gnss_source: gps_raw_int            # or global_position_int
  imu_message: highres_imu            # or scaled_imu, raw_imu
  origin_lat_deg: 45.5017             # local ENU origin; omit both to anchor at the first fix
  origin_lon_deg: -73.5673
  sensor_timeout_s: 10.0
trajectory:
  scenario: scenarios/s_curve.yaml    # relative to this file
estimator:                # when the state is estimated, not given (crawlerd evaluate --state estimated)
  kind: filter            # filter (EKF, daemon/estimation/ekf.py) | direct (the paper's eq. 6 on sensors)
  filter:
    initial_position_sigma_m: 0.02          # 1σ of the start pose the vehicle is given
    initial_heading_sigma_rad: 0.005
    initial_speed_ratio_sigma: 0.01         # k in v_ox = k V̄ + b Δ: straight-line slip, 1σ
    initial_inverse_tread_sigma_per_m: 1.0  # a = 1/T̄
    initial_icr_ratio_sigma: 0.1            # b = y_ō/T̄ and c = −x_ō/T̄
    initial_gyro_scale_sigma: 0.0           # s_g, the gyro scale error in z = (1 + s_g) ω + b_g; 0: exact (the test vehicle's IMU is the simulated exact one)
    speed_ratio_walk_per_rts: 1.0e-4        # random walks of the slip parameters (per √s)
    inverse_tread_walk_per_m_rts: 0.05
    icr_ratio_walk_per_rts: 0.005
    odometry_sigma_m_per_rtm: 1.0e-3        # unmodelled slip, per √m of travel
    heading_sigma_rad_per_rtm: 1.0e-3       # ... per √m of track speed difference travelled
    gate_probability: 0.999                 # χ² gate on GNSS position and velocity
    gyro_inflation_probability: 1.0e-6      # a gyro innovation this unlikely grows the slip variance
    yaw_model_sigma_ratio: 0.01             # ω = aΔ holds to this fraction (drive/soil lag)
    track_spin_max_s: 0.3                   # gyro and belts disagree this long: a spin, not a new slip
    float_sigma_scale: 1.0                  # RTK float after fixed, less its offset: position σ times this
    max_consecutive_rejections: 5           # then the GNSS solution moved: re-anchor on it
    history_s: 0.6                          # longest GNSS latency handled
    flush_every_steps: 10                   # covariance propagation at least this often
  direct:                 # complementary pose filter of the direct method, gains per fix
    position_gain: 0.3
    heading_gain: 0.3
    gyro_bias_gain: 0.02
    min_course_speed_mps: 0.1
  imu:                    # the fitted gyro's datasheet figures (consumer MEMS)
    rate_hz: 200
    gyro_noise_density_radps_per_rthz: 2.4e-4
    gyro_bias_sigma_radps: 1.7e-3
    gyro_bias_walk_radps_per_rts: 2.0e-5
telemetry:                # under ProtectSystem=strict only the unit's LogsDirectory is writable
  path: /var/log/crawlerd/telemetry.csv
  max_file_mb: 50
  files_kept: 10

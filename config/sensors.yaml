# Sensor presets for the simulated vehicle (sim/scenario/sensors.py). A scenario picks them by name in
# its `sensors:` block, or gives inline values with the same keys. Units are in the key names;
# noise densities are per √Hz (σ per sample = density × √rate), bias walks per √s.
encoders:
  counts_per_rev: 4096        # motor encoder counts per revolution, after x4 decoding
  gear_ratio: 20              # motor revolutions per sprocket revolution
  sprocket_radius_m: 0.06     # belt travel per sprocket radian (4.6 µm per count)
imu:
  consumer_mems:              # a BMI088 / ICM-42688 class part, factory-calibrated only
    rate_hz: 200
    gyro_noise_density_radps_per_rthz: 2.4e-4   # 0.014 °/s/√Hz
    gyro_bias_sigma_radps: 1.7e-3               # 0.1 °/s left after the turn-on calibration
    gyro_bias_walk_radps_per_rts: 2.0e-5        # in-run drift
    accel_noise_density_mps2_per_rthz: 1.7e-3   # 175 µg/√Hz
    accel_bias_sigma_mps2: 0.05                 # 5 mg
    accel_bias_walk_mps2_per_rts: 1.0e-4
  realistic_mems:             # consumer_mems with a scale-factor error and bias steps
    rate_hz: 200
    gyro_noise_density_radps_per_rthz: 2.4e-4
    gyro_bias_sigma_radps: 1.7e-3
    gyro_bias_walk_radps_per_rts: 2.0e-5
    accel_noise_density_mps2_per_rthz: 1.7e-3
    accel_bias_sigma_mps2: 0.05
    accel_bias_walk_mps2_per_rts: 1.0e-4
    gyro_scale_factor_error: 0.01               # 1 %: factory calibration is of the bias only
    gyro_bias_step_rate_per_s: 0.02             # a bias step every 50 s (temperature, shock)
    gyro_bias_step_sigma_radps: 2.0e-3
gnss:
  rtk:                        # RTK fixed, an F9P-class receiver
    rtk: true                 # it reports fix type 6 (RTK fixed), 5 in a float spell; else 3 (3D)
    rate_hz: 5
    sigma_m: 0.02
    sigma_vel_mps: 0.03
    latency_s: 0.1
    dropout_probability: 0.01
  standard:                   # single-frequency autonomous fix
    rate_hz: 1
    sigma_m: 1.5
    sigma_vel_mps: 0.1
    latency_s: 0.2
    dropout_probability: 0.02
  realistic_rtk:              # RTK as it is: correlated error, multipath, spells of float
    rtk: true
    rate_hz: 5
    sigma_m: 0.015            # white, and the σ reported while fixed
    sigma_vel_mps: 0.03
    latency_s: 0.1
    dropout_probability: 0.01
    correlated_sigma_m: 0.01  # Gauss–Markov, beyond the white part
    correlated_time_s: 30
    multipath_rate_per_s: 0.01      # an excursion every 100 s ...
    multipath_m: 0.08               # ... of 8 cm ...
    multipath_duration_s: 4         # ... for 4 s
    float_rate_per_s: 0.008         # RTK float every 2 min ...
    float_duration_s: 8             # ... for 8 s on average
    float_sigma_m: 0.2              # the float solution's error
    float_reported_sigma_ratio: 0.3 # it reports 6 cm: wrong by a factor 3
  cheap_gnss:                 # single-frequency: a wandering bias the reported σ leaves out
    rate_hz: 5
    sigma_m: 0.3
    sigma_vel_mps: 0.1
    latency_s: 0.15
    dropout_probability: 0.02
    correlated_sigma_m: 1.2
    correlated_time_s: 120
    multipath_rate_per_s: 0.03
    multipath_m: 1.0
    multipath_duration_s: 5
setups:                       # whole fitted sets: crawlerd evaluate --sensors NAME
  rtk:                        # the filter's own model: white noise of the σ it reports
    gnss: rtk
    imu: consumer_mems
  realistic_rtk:              # what an F9P and a MEMS part do in the field
    gnss: realistic_rtk
    imu: realistic_mems
    encoders: &stony
      counts_per_rev: 4096
      gear_ratio: 20
      sprocket_radius_m: 0.06
      stone_rate_per_m: 0.2       # a stone every 5 m of belt travel, per track
      stone_slip_m: 0.02          # the track spins 2 cm on it ...
      stone_duration_s: 0.2       # ... over 0.2 s: the encoder counts travel the ground did not
  cheap_gnss:                 # a single-frequency receiver, the same IMU and tracks
    gnss: cheap_gnss
    imu: realistic_mems
    encoders: *stony
default_imu: consumer_mems    # fitted when a scenario names no IMU
default_gnss: rtk             # ... and no GNSS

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
gnss:
  rtk:                        # RTK fixed, an F9P-class receiver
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
default_imu: consumer_mems    # fitted when a scenario names no IMU
default_gnss: rtk             # ... and no GNSS

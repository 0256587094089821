# The HIL run's scenario: the shipped s_curve's first 16 s (config/scenarios/s_curve.yaml,
# same waypoints), with the IMU at 25 Hz, below the HIL loop's 50 Hz (config/hil.yaml).
# Why: the daemon's EKF (daemon/estimation/ekf.py, VirtualModelFilter.step) fuses a GNSS fix only
# in a cycle that brought no IMU sample; with the 200 Hz consumer_mems IMU every 50 Hz cycle
# brings one, so no fix is ever fused and the heading drifts (the filter puts the yaw rate
# into gyro bias). Kept out of config/scenarios/, so `crawlerd evaluate` does not run it.
name: hil_s_curve
soil: dry_clay
vehicle: {}
sensors:
  imu:                          # consumer_mems (config/sensors.yaml) at 25 Hz
    rate_hz: 25
    gyro_noise_density_radps_per_rthz: 2.4e-4
    gyro_bias_sigma_radps: 1.7e-3
    gyro_bias_walk_radps_per_rts: 2.0e-5
    accel_noise_density_mps2_per_rthz: 1.7e-3
    accel_bias_sigma_mps2: 0.05
    accel_bias_walk_mps2_per_rts: 1.0e-4
  gnss: rtk
trajectory:
  waypoints:
    - [0.0, 0.0, 0.0]
    - [0.5, 0.0298, 0.0001]
    - [1.0, 0.1074, 0.0007]
    - [1.5, 0.2497, 0.0036]
    - [2.0, 0.4396, 0.0111]
    - [2.5, 0.6392, 0.0235]
    - [3.0, 0.8385, 0.0403]
    - [3.5, 1.0374, 0.0614]
    - [4.0, 1.2358, 0.0866]
    - [4.5, 1.4337, 0.1158]
    - [5.0, 1.631, 0.1486]
    - [5.5, 1.8276, 0.185]
    - [6.0, 2.0237, 0.2246]
    - [6.5, 2.2191, 0.2672]
    - [7.0, 2.4139, 0.3125]
    - [7.5, 2.6081, 0.3602]
    - [8.0, 2.8018, 0.41]
    - [8.5, 2.995, 0.4616]
    - [9.0, 3.1878, 0.5148]
    - [9.5, 3.3803, 0.5693]
    - [10.0, 3.5724, 0.6247]
    - [10.5, 3.7644, 0.6807]
    - [11.0, 3.9563, 0.7371]
    - [11.5, 4.1482, 0.7936]
    - [12.0, 4.3401, 0.8499]
    - [12.5, 4.5322, 0.9056]
    - [13.0, 4.7245, 0.9605]
    - [13.5, 4.9171, 1.0143]
    - [14.0, 5.1101, 1.0667]
    - [14.5, 5.3036, 1.1174]
    - [15.0, 5.4976, 1.1661]
    - [15.5, 5.6921, 1.2125]
    - [16.0, 5.8872, 1.2563]

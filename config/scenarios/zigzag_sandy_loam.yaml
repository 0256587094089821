# Zig-zag at 0.5 m/s: corners of 26° (blended) and 71° (stop → pivot → go) to both
# sides of the 60° pivot angle, left and right.
# On Wong's sandy loam (15 % moisture). The vehicle starts at rest at the origin heading along +x;
# the plan takes 35.1 s, the run 40 s (it ends at rest on the last waypoint).
name: zigzag_sandy_loam
soil: sandy_loam_15
vehicle: {}
path:
  cruise_speed_mps: 0.5
  limits: {accel_mps2: 0.5, decel_mps2: 0.5, lateral_accel_mps2: 0.3, turn_rate_radps: 1.0,
           turn_accel_radps2: 2.0, pivot_angle_deg: 60}
  waypoints:
    - [0, 0]
    - [3, 0]
    - [5.5, 1.2]
    - [7.5, -0.8]
    - [10, 0.4]
    - [13, 0.4]
duration_s: 40

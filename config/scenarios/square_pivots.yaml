# 4 × 4 m square at 0.5 m/s: four 90° corners, each sharper than the 60° pivot
# angle, so stop → pivot → go at each; ends at rest at the start.
# On dry clay, the paper's ground. The vehicle starts at rest at the origin heading along +x;
# the plan takes 42.2 s, the run 47 s (it ends at rest on the last waypoint).
name: square_pivots
soil: dry_clay
vehicle: {}
path:
  cruise_speed_mps: 0.5
  limits: {accel_mps2: 0.5, decel_mps2: 0.5, lateral_accel_mps2: 0.3, turn_rate_radps: 1.0,
           turn_accel_radps2: 2.0, pivot_angle_deg: 60}
  waypoints:
    - [0, 0]
    - [4, 0]
    - [4, 4]
    - [0, 4]
    - [0, 0]
duration_s: 47

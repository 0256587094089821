# Stop and hold in the middle: 4 m straight, a 3 s stop at x = 4 m on the straight,
# then two blended 27° corners, 0.5 m/s.
# On dry clay, the paper's ground. The vehicle starts at rest at the origin heading along +x;
# the plan takes 22.4 s, the run 27 s (it ends at rest on the last waypoint).
name: stop_and_hold
soil: dry_clay
vehicle: {}
path:
  cruise_speed_mps: 0.5
  limits: {accel_mps2: 0.5, decel_mps2: 0.5, lateral_accel_mps2: 0.3, turn_rate_radps: 1.0,
           turn_accel_radps2: 2.0, pivot_angle_deg: 60}
  waypoints:
    - [0, 0]
    - {x_m: 4, y_m: 0, hold_s: 3}
    - [6, 1]
    - [8, 1]
duration_s: 27

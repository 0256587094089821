# Out and back: 5 m out at 0.5 m/s, a 180° pivot, 5 m back to the start.
# On dry clay, the paper's ground. The vehicle starts at rest at the origin heading along +x;
# the plan takes 25.6 s, the run 31 s (it ends at rest on the last waypoint).
name: out_and_back
soil: dry_clay
vehicle: {}
path:
  cruise_speed_mps: 0.5
  limits: {accel_mps2: 0.5, decel_mps2: 0.5, lateral_accel_mps2: 0.3, turn_rate_radps: 1.0,
           turn_accel_radps2: 2.0, pivot_angle_deg: 60}
  waypoints:
    - [0, 0]
    - [5, 0]
    - [0, 0]
duration_s: 31

# S-curve y = 0.75 (1 − cos(πx/4)), x = 0..12 m, 0.8 m/s: dry sand, dry clay for
# 4 ≤ x ≤ 8 m (a strip across the path), dry sand again.
# Terrain that changes (issue 15): Table 1 vehicle, start at rest at the origin heading
# along +x. Waypoints every 0.5 s along the curve, with a 2 s speed ramp from a tenth
# of the path speed; the spline through them is the trajectory.
name: sand_clay_sand_fast
soil: dry_sand
vehicle: {}
soil_regions:
  - name: clay
    soil: dry_clay
    strip: {point_m: [6.0, 0.0], heading_deg: 90, width_m: 4.0}
trajectory:
  waypoints:
    - [0.0, 0.0, 0.0]
    - [0.5, 0.0596, 0.0008]
    - [1.0, 0.2145, 0.0106]
    - [1.5, 0.4952, 0.056]
    - [2.0, 0.8594, 0.1645]
    - [2.5, 1.2269, 0.3221]
    - [3.0, 1.5811, 0.5077]
    - [3.5, 1.9277, 0.7074]
    - [4.0, 2.2729, 0.9095]
    - [4.5, 2.6231, 1.1026]
    - [5.0, 2.9845, 1.2738]
    - [5.5, 3.3613, 1.4076]
    - [6.0, 3.7531, 1.4859]
    - [6.5, 4.1524, 1.4946]
    - [7.0, 4.5469, 1.4319]
    - [7.5, 4.9275, 1.3097]
    - [8.0, 5.2922, 1.1458]
    - [8.5, 5.6446, 0.9566]
    - [9.0, 5.9905, 0.7556]
    - [9.5, 6.3361, 0.5543]
    - [10.0, 6.688, 0.3642]
    - [10.5, 7.0519, 0.1985]
    - [11.0, 7.4316, 0.0735]
    - [11.5, 7.8256, 0.007]
    - [12.0, 8.225, 0.0117]
    - [12.5, 8.6174, 0.0865]
    - [13.0, 8.995, 0.2176]
    - [13.5, 9.3572, 0.3872]
    - [14.0, 9.7079, 0.5795]
    - [14.5, 10.0532, 0.7814]
    - [15.0, 10.3996, 0.9815]
    - [15.5, 10.7532, 1.1682]
    - [16.0, 11.1199, 1.3278]
    - [16.5, 11.5024, 1.4435]
    - [17.0, 11.8982, 1.4976]

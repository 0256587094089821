# 1 m straight, then a left arc of radius 2 m through 270°, 0.8 m/s: dry clay,
# and loose sand beyond y = 2 m (the turn's second half and more).
# Terrain that changes (issue 15): Table 1 vehicle, start at rest at the origin heading
# along +x. Waypoints every 0.5 s along the curve, with a 2 s speed ramp from a tenth
# of the path speed; the spline through them is the trajectory.
name: firm_to_soft_turn_fast
soil: dry_clay
vehicle: {}
soil_regions:
  - name: soft
    soil: loose_sand
    polygon: [[-20.0, 2.0], [20.0, 2.0], [20.0, 20.0], [-20.0, 20.0]]
trajectory:
  waypoints:
    - [0.0, 0.0, 0.0]
    - [0.5, 0.0597, 0.0]
    - [1.0, 0.2149, 0.0]
    - [1.5, 0.4994, 0.0]
    - [2.0, 0.8796, 0.0]
    - [2.5, 1.2787, 0.0195]
    - [3.0, 1.6666, 0.1144]
    - [3.5, 2.028, 0.2844]
    - [4.0, 2.3483, 0.5229]
    - [4.5, 2.6149, 0.8202]
    - [5.0, 2.8171, 1.1645]
    - [5.5, 2.9469, 1.5422]
    - [6.0, 2.999, 1.9381]
    - [6.5, 2.9715, 2.3365]
    - [7.0, 2.8653, 2.7214]
    - [7.5, 2.6848, 3.0777]
    - [8.0, 2.4372, 3.3909]
    - [8.5, 2.1322, 3.6487]
    - [9.0, 1.7821, 3.8408]
    - [9.5, 1.4008, 3.9594]
    - [10.0, 1.0035, 4.0]
    - [10.5, 0.6061, 3.9608]
    - [11.0, 0.2244, 3.8435]
    - [11.5, -0.1264, 3.6527]
    - [12.0, -0.4323, 3.3959]
    - [12.5, -0.681, 3.0836]
    - [13.0, -0.8628, 2.728]
    - [13.5, -0.9703, 2.3434]

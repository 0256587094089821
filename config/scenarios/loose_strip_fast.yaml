# 1.5 m straight, then a left arc of radius 3 m through 150°, 0.8 m/s, on dry
# clay; a 1.2 m strip of loose sand crosses the arc at about 50° near its 60° point.
# Terrain that changes (issue 15): Table 1 vehicle, start at rest at the origin heading
# along +x. Waypoints every 0.5 s along the curve, with a 2 s speed ramp from a tenth
# of the path speed; the spline through them is the trajectory.
name: loose_strip_fast
soil: dry_clay
vehicle: {}
soil_regions:
  - name: loose
    soil: loose_sand
    strip: {point_m: [4.1, 1.5], heading_deg: 110, width_m: 1.2}
trajectory:
  waypoints:
    - [0.0, 0.0, 0.0]
    - [0.5, 0.0596, 0.0]
    - [1.0, 0.2149, 0.0]
    - [1.5, 0.4994, 0.0]
    - [2.0, 0.8796, 0.0]
    - [2.5, 1.2797, 0.0]
    - [3.0, 1.6795, 0.0054]
    - [3.5, 2.0761, 0.0558]
    - [4.0, 2.4623, 0.1585]
    - [4.5, 2.8315, 0.3117]
    - [5.0, 3.1771, 0.5126]
    - [5.5, 3.4929, 0.7576]
    - [6.0, 3.7733, 1.0424]
    - [6.5, 4.0134, 1.362]
    - [7.0, 4.2088, 1.7107]
    - [7.5, 4.3562, 2.0822]
    - [8.0, 4.4528, 2.4701]
    - [8.5, 4.4971, 2.8673]
    - [9.0, 4.4881, 3.2669]
    - [9.5, 4.4261, 3.6618]
    - [10.0, 4.3122, 4.0449]
    - [10.5, 4.1483, 4.4095]
    - [11.0, 3.9374, 4.749]
    - [11.5, 3.6833, 5.0575]
    - [12.0, 3.3904, 5.3295]
    - [12.5, 3.0639, 5.5601]

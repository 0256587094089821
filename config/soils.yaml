# Soil catalogue (Bekker–Wong parameters), from Wong, "Theory of Ground Vehicles", as tabulated
# in shared/reference/soils.md. Units are in the key names:
#   cohesion_kpa c, friction_angle_deg phi (Mohr–Coulomb shear strength),
#   shear_modulus_m K (Janosi–Hanamoto shear deformation modulus),
#   sinkage_exponent n, k_c_kn_per_m_n1 k_c [kN/m^(n+1)], k_phi_kn_per_m_n2 k_phi [kN/m^(n+2)]
#   (pressure–sinkage, used for the compaction resistance).
# K is not in Wong's table; the values follow his guidance (about 0.6 cm for clay at maximum
# compaction, about 1 cm for firm sandy ground, about 2.5 cm for loose sand) or the reference.
soils:
  dry_clay:
    description: >-
      The paper's "dry clay" (its values, from Ahmadi, Polotski & Hurteau 2000, are not
      public here). Chosen: Wong's clayey soil at 38 % moisture (Thailand), the drier of his
      two clayey soils, with K = 0.6 cm, his figure for clay at maximum compaction. On the
      paper's vehicle it gives track ICRs near ±0.27 m (T̄ ≈ 1.6 T) and a yaw rate of 0.63 of
      the ideal model's, the figures the reference lists for Coulomb-type soil.
    cohesion_kpa: 4.14
    friction_angle_deg: 13
    shear_modulus_m: 0.006
    sinkage_exponent: 0.5
    k_c_kn_per_m_n1: 13.19
    k_phi_kn_per_m_n2: 692.15
  clayey_soil_55:
    description: Wong, clayey soil 55 % moisture (Thailand); wet, weak clay.
    cohesion_kpa: 2.07
    friction_angle_deg: 10
    shear_modulus_m: 0.02
    sinkage_exponent: 0.7
    k_c_kn_per_m_n1: 16.03
    k_phi_kn_per_m_n2: 1262.53
  lean_clay_22:
    description: >-
      Wong, lean clay 22 % moisture (WES): high-cohesion clay. Its shear strength is near 8
      times the vehicle's weight per track, so turning the paper's 40 kg vehicle needs far
      more than its 300 N per track: it barely turns (a stiffness test for the simulator).
    cohesion_kpa: 68.95
    friction_angle_deg: 20
    shear_modulus_m: 0.006
    sinkage_exponent: 0.2
    k_c_kn_per_m_n1: 16.43
    k_phi_kn_per_m_n2: 1724.69
  heavy_clay_25:
    description: Wong, heavy clay 25 % moisture (WES); high-cohesion clay, like lean_clay_22.
    cohesion_kpa: 68.95
    friction_angle_deg: 34
    shear_modulus_m: 0.006
    sinkage_exponent: 0.13
    k_c_kn_per_m_n1: 12.70
    k_phi_kn_per_m_n2: 1555.95
  sandy_loam_15:
    description: Wong, sandy loam 15 % moisture (LLL); K = 2 cm.
    cohesion_kpa: 1.72
    friction_angle_deg: 29
    shear_modulus_m: 0.02
    sinkage_exponent: 0.7
    k_c_kn_per_m_n1: 5.27
    k_phi_kn_per_m_n2: 1515.04
  dry_sand:
    description: Wong, dry sand (LLL); K = 2 cm.
    cohesion_kpa: 1.04
    friction_angle_deg: 28
    shear_modulus_m: 0.02
    sinkage_exponent: 1.1
    k_c_kn_per_m_n1: 0.99
    k_phi_kn_per_m_n2: 1528.43
  lete_sand:
    description: Wong, LETE sand; K = 1.2 cm.
    cohesion_kpa: 1.3
    friction_angle_deg: 31.1
    shear_modulus_m: 0.012
    sinkage_exponent: 0.79
    k_c_kn_per_m_n1: 102
    k_phi_kn_per_m_n2: 5301
  north_gower_clayey_loam:
    description: Wong, North Gower clayey loam 46 % moisture; K = 2 cm.
    cohesion_kpa: 6.1
    friction_angle_deg: 26.6
    shear_modulus_m: 0.02
    sinkage_exponent: 0.73
    k_c_kn_per_m_n1: 41.6
    k_phi_kn_per_m_n2: 2471
  loose_sand:
    description: Dry sand (LLL) shear strength with K = 2.5 cm, Wong's figure for loose sand.
    cohesion_kpa: 1.04
    friction_angle_deg: 28
    shear_modulus_m: 0.025
    sinkage_exponent: 1.1
    k_c_kn_per_m_n1: 0.99
    k_phi_kn_per_m_n2: 1528.43

# The issue-17 sweep: the shipped paths x 4 soils x 10 sensor noise draws, the paper's gains,
# estimated state (the EKF on simulated encoders, IMU and RTK GNSS): 200 runs.
#   crawlerd sweep config/sweeps/paths_soils_seeds.yaml --out out/sweep
# The five timed paths by name: a glob would take the missions too (13 files, 520 runs).
scenarios: [scenarios/fast_s_curve.yaml, scenarios/figure_eight.yaml,  # relative to this file,
            scenarios/lane_change.yaml, scenarios/s_curve.yaml,        # else to config/
            scenarios/tight_turn.yaml]
soils: [dry_clay, loose_sand, sandy_loam_15, clayey_soil_55]
state: estimated
seeds: 10

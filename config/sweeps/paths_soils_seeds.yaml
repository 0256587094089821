# The issue-17 sweep: the shipped paths x 4 soils x 10 sensor noise draws, the paper's gains,
# estimated state (the EKF on simulated encoders, IMU and RTK GNSS): 200 runs.
#   crawlerd sweep config/sweeps/paths_soils_seeds.yaml --out out/sweep
scenarios: [scenarios/*.yaml]       # relative to this file, else to config/
soils: [dry_clay, loose_sand, sandy_loam_15, clayey_soil_55]
state: estimated
seeds: 10

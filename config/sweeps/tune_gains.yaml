# Tune the law's gains K_x, K_y, K_θ for the lowest p90 RMS position error over the shipped
# paths x 4 soils (truth through the 10 Hz filter, the paper's setting), holding out two paths
# and one soil to report the tuned and the paper's gains on runs no trial saw. The paper's five
# paths and the four missions, each once (the `*_sandy_loam` missions are the same paths on a
# soil this spec sweeps); the terrain and recovery scenarios test other things.
#   crawlerd tune config/sweeps/tune_gains.yaml --out out/tune
scenarios: [scenarios/fast_s_curve.yaml, scenarios/figure_eight.yaml, scenarios/lane_change.yaml,
            scenarios/s_curve.yaml, scenarios/tight_turn.yaml, scenarios/out_and_back.yaml,
            scenarios/square_pivots.yaml, scenarios/stop_and_hold.yaml, scenarios/zigzag.yaml]
soils: [dry_clay, loose_sand, sandy_loam_15, clayey_soil_55]
tune:
  trials: 40
  seed: 0
  objective: {metric: rms_position_error_m, quantile: 0.9}
  holdout: {paths: 0.2, soils: 0.25, seed: 0}
  search:
    controller.gains.kx: {low: 0.2, high: 10, log: true}
    controller.gains.ky: {low: 0.2, high: 20, log: true}
    controller.gains.ktheta: {low: 0.2, high: 10, log: true}

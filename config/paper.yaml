# The paper's simulation (DESIGN.md §2): Table 1 vehicle, 1 ms loop, 10 Hz low-pass, the
# paper's printed gains K_x, K_y, K_θ = 1, 1, 0.81 (a damping of 0.405 by ζ = K_θ/(2√K_y),
# where the text says 0.9). `crawlerd evaluate --config config/paper.yaml` reproduces the
# README's paper table (tests/test_paper_table.py, to 1e-6 m). Every other key: its default.
vehicle:
  tread_m: 0.34
  track_length_m: 0.55
  track_width_m: 0.08
loop:
  rate_hz: 1000
controller:
  gains: {kx: 1.0, ky: 1.0, ktheta: 0.81}
  filter_cutoff_hz: 10
  fixed_icr:
    identified_on: loose_sand
trajectory:
  scenario: scenarios/s_curve.yaml

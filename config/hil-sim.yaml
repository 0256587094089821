# crawlerd sim for the HIL run on vcan0 (config/hil.yaml is the daemon's side). As
# config/sim.yaml, but stepped at a rate the emulated HIL guest sustains: the plant still
# integrates in 1 ms substeps (sim/hardware/simulated.py); the drives answer SYNC once per step.
sim:
  scenario: hil-scenario.yaml
  can:
    interface: socketcan
    channel: vcan0
    bitrate: 1000000
  left_node_id: 1
  right_node_id: 2
  mavlink_connection: udpout:127.0.0.1:14550
  origin_lat_deg: 45.5017
  origin_lon_deg: -73.5673
  seed: 7
  rate_hz: 100
  status_period_s: 5

# crawlerd sim: the simulated vehicle as its own process (sim/commands/sim_config.py). Units in key names.
# On a host with SocketCAN: `ip link add dev vcan0 type vcan && ip link set vcan0 up` first.
# interface: udp_multicast (channel 239.74.163.2) only inside a private network namespace
# holding just loopback (tests/netns.py); crawlerd refuses it anywhere else.
sim:
  scenario: scenarios/s_curve.yaml   # relative to this file; --scenario overrides
  can:
    interface: socketcan
    channel: vcan0
    bitrate: 1000000
  left_node_id: 1
  right_node_id: 2
  invert_left: false                 # motor mounted mirrored: encoder counts run backwards
  invert_right: false
  mavlink_connection: udpout:127.0.0.1:14550
  mavlink_system_id: 1
  imu_message: highres_imu           # highres_imu | scaled_imu | raw_imu
  attitude_rate_hz: 0                # > 0: also ATTITUDE from the true heading
  origin_lat_deg: 45.5017            # ENU origin of the simulated world (as default.yaml's)
  origin_lon_deg: -73.5673
  origin_alt_m: 0.0
  seed: 7                            # sensor noise; omit for the scenario's own seed
  rate_hz: 1000                      # real-time step rate
  realtime_priority: 0               # 1-99: SCHED_FIFO for the stepping thread, where allowed
  status_period_s: 10

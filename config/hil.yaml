# crawlerd run on SocketCAN vcan0 against `crawlerd sim --config config/hil-sim.yaml`: the
# HIL run (make hil, tests/hil/hil_scenario.py). Units are in the key names; what is not
# given is config/default.yaml's value (daemon/config/schema.py). The HIL guest runs under software
# emulation (~12x slower than the host), so the loop runs at a modest rate and the
# heartbeats allow for the guest's scheduling jitter; loop timing is measured on the host.
loop:
  rate_hz: 50             # sustained by the emulated guest alongside the simulator
can:
  interface: socketcan
  channel: vcan0
  bitrate: 1000000
drives:
  left_node_id: 1         # as config/hil-sim.yaml
  right_node_id: 2
  bring_up_timeout_s: 60.0     # the simulator, standing, serves its bus every 0.1-0.6 s
  sdo_timeout_s: 3.0           # in the guest (its plant steps are slowest at rest)
  step_timeout_s: 5.0
  heartbeat:
    daemon_node_id: 127        # heartbeat COB-ID 0x77F
    producer_period_s: 0.1
    consumer_timeout_s: 0.5    # a drive quick-stops 0.5 s after the daemon's last heartbeat
    drive_period_s: 0.5
  ramps:
    quick_stop_decel_mps2: 6.0 # belt speed 0.4 m/s stops in 67 ms after the timeout
mavlink:
  connection: udpin:127.0.0.1:14550   # config/hil-sim.yaml sends there (udpout)
  origin_lat_deg: 45.5017             # the simulated world's ENU origin (hil-sim.yaml)
  origin_lon_deg: -73.5673
  sensor_timeout_s: 60.0              # the simulator may still be starting
trajectory:
  scenario: hil-scenario.yaml         # the simulator's; the run stops after --duration
estimator:
  imu:
    rate_hz: 25           # the HIL scenario's IMU (config/hil-scenario.yaml says why)
safety:                   # deadlines for the emulated guest: 50 Hz loop, 25 Hz IMU, and a
                          # simulator that under TCG steps 1.5-5x slower than real time, so
                          # its TPDOs and sensor messages pause for 0.3 s and more
  feedback_timeout_s: 2.0         # TPDO1 comes once per SYNC (per 20 ms cycle) when on time
  feedback_frozen_s: 3.0
  drive_heartbeat_timeout_s: 2.5  # 5 × the drives' 0.5 s heartbeat
  can_send_fail_s: 0.5
  gnss_timeout_s: 3.0
  imu_timeout_s: 2.0              # 50 periods of the 25 Hz IMU
  overruns_max: 40                # late cycles of the 50 per second

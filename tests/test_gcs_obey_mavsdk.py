"""MAVSDK, unchanged (MissionRaw, Action, Param), commanding crawlerd and the simulated vehicle
in real time with `gcs.autostart: false` (issue 14 targets): a mission with a pivot corner
uploaded, arm, AUTO; HOLD mid-mission stops within the deceleration distance; AUTO again
resumes it; every MISSION_ITEM_REACHED, the mission reported complete, the vehicle at rest
within 5 cm of the last waypoint; RTL back within 10 cm of home; a gain set over PARAM_SET
applied within one cycle of its acceptance, a locked key refused. One run: ~30 s."""

from __future__ import annotations

import asyncio
import math
import time

import mavsdk.asyncio as mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.plugins.mission_raw import MissionItem

from daemon.core.controllers import VirtualRobotController
from drivers.mavlink.wire import mavlink
from tests.gcs_rig import CRUISE_MPS, ObeyingRig, distance, speed

CORNER = (2.5, 0.0)  # 90° left turn here: sharper than the 60° pivot angle, so a pivot
LAST = (2.5, 1.5)


def raw_item(rig: ObeyingRig, seq: int, east_m: float, north_m: float) -> MissionItem:
    lat, lon = rig.geodetic(east_m, north_m)
    return MissionItem(seq, 6 if seq else 0, 16, int(seq == 0), 1, 0.0, 0.0, 0.0, math.nan,
                       round(lat * 1e7), round(lon * 1e7), 0.0, 0)


async def finished(mission: MissionRawAsync, timeout_s: float) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if await mission.is_mission_finished():
            return True
        await asyncio.sleep(0.2)
    return False


async def scenario(rig: ObeyingRig) -> dict[str, object]:
    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    out: dict[str, object] = {}
    async with mavsdk.Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpout://127.0.0.1:{rig.port}")
        system = await sdk.first_autopilot(timeout_s=10.0)
        assert system is not None
        mission, action, param = MissionRawAsync(system), ActionAsync(system), ParamAsync(system)
        await mission.upload_mission([raw_item(rig, 0, 0.0, 0.0), raw_item(rig, 1, *CORNER),
                                      raw_item(rig, 2, *LAST)])
        out["disarmed_still"] = speed(rig.truth())
        home = rig.truth()
        await action.arm()
        await mission.start_mission()
        # HOLD at cruise on the first leg
        rig.cruising_past(1.2)
        await action.hold()
        out["hold_rest"] = rig.at_rest(5)
        await mission.start_mission()  # resumes at the item not yet reached
        out["finished"] = await finished(mission, 40)
        out["mission_rest"] = rig.at_rest(5)
        stops = len(rig.hold_applied)
        await action.return_to_launch()
        out["rtl_rest"], out["home"] = rig.stopped_after(stops, 30), home
        await param.set_param_float("GAIN_KX", 1.5)
        try:
            await param.set_param_float("LOOP_RATE_HZ", 500.0)
            out["locked"] = "accepted"
        except Exception as exc:
            out["locked"] = type(exc).__name__
        await action.disarm()
    return out


def test_mavsdk_flies_a_mission_holds_returns_and_tunes_crawlerd() -> None:
    rig = ObeyingRig()
    rig.start()
    try:
        out = asyncio.run(asyncio.wait_for(scenario(rig), 120))
    finally:
        rig.close()
    daemon = rig.daemon
    assert out["disarmed_still"] == 0.0
    # HOLD: from the true pose where the loop took the stop order to rest, within the
    # deceleration distance of a ramp at a through drives that lag it by τ_a (a first-order
    # lag adds v τ to any stop): v²/(2a) + v (τ_a + 10 ms), the 10 ms the order's way to the
    # belts (the next cycle, its RPDO and SYNC, the drive's next step: 4 ms measured on a
    # quiet host, up to 8 ms on a loaded one); the tracks' slip while braking on clay adds
    # under 1 mm (body and belt travel compared)
    (_, at_hold), *_ = rig.hold_applied
    v, decel = speed(at_hold), daemon.config.safety.stop_decel_mps2
    lag = daemon.config.controller.at_rest.actuator_lag_s + 0.010
    stop = distance(out["hold_rest"], at_hold.pose.x_m, at_hold.pose.y_m)
    bound = v * v / (2 * decel) + v * lag
    print(f"HOLD at {v:.3f} m/s: stopped in {stop:.4f} m; v²/(2a) = {v * v / 2 / decel:.4f} m"
          f", + v (τ_a + 10 ms) = {bound:.4f} m")
    assert v > 0.8 * CRUISE_MPS and stop <= bound
    reached = [m.seq for m in rig.monitor.of("MISSION_ITEM_REACHED")]
    assert reached == [1, 2], reached
    assert out["finished"]
    assert any(m.mission_state == mavlink.MISSION_STATE_COMPLETE
               for m in rig.monitor.of("MISSION_CURRENT"))
    end_error = distance(out["mission_rest"], *LAST)
    home = out["home"]
    home_error = distance(out["rtl_rest"], home.pose.x_m, home.pose.y_m)
    print(f"at rest {end_error:.4f} m from the last waypoint, {home_error:.4f} m from home")
    assert end_error <= 0.05 and home_error <= 0.10
    # PARAM_SET: applied at the end of the cycle that ran when it was accepted (or of the
    # next one, if it was accepted between two): cycle counts, not clock times
    (offered_cycle, pending), = list(daemon.param_offers)
    assert pending.done.is_set()
    applied_cycle, = rig.tuning_cycles
    print(f"GAIN_KX accepted after cycle {offered_cycle}, applied after {applied_cycle}")
    assert applied_cycle - offered_cycle <= 1
    assert isinstance(daemon.loop.controller, VirtualRobotController)
    assert daemon.loop.controller.law.gains.kx == 1.5
    assert out["locked"] != "accepted" and daemon.config.loop.rate_hz == 1000
    summary = daemon.summary()
    assert summary["gcs_handler_errors"] == 0 and daemon.gcs.pilot_errors == 0
    assert daemon.failure is None and summary["setpoints_rejected"] == 0

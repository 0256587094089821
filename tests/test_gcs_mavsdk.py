"""MAVSDK, unchanged, against the GCS link (issue 14 targets, the parts the protocol core
answers without the loop): connect as an ArduPilot rover, MissionRaw upload and download
of a mission with a pivot corner, arm, AUTO by start_mission, HOLD, RTL, PARAM_SET of a live
gain and refusal of a locked key, on the protocol core alone (the vehicle stands still).
The loop flying it: tests/test_gcs_obey_mavsdk.py."""

from __future__ import annotations

import asyncio
import math

import mavsdk.asyncio as mavsdk
import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.plugins.mission_raw import MissionItem

from daemon.config.schema import load_config
from daemon.gcs.modes import RoverMode
from daemon.gcs.params import ParameterServer
from tests.gcs_bench import FRAME, LiveVehicle


def raw_item(seq: int, command: int, east_m: float = 0.0, north_m: float = 0.0,
             p1: float = 0.0, p2: float = 0.0, frame: int = 6) -> MissionItem:
    lat, lon, _ = FRAME.to_geodetic(east_m, north_m, 0.0)
    return MissionItem(seq, frame, command, int(seq == 0), 1, p1, p2, 0.0, math.nan,
                       round(lat * 1e7), round(lon * 1e7), 0.0, 0)


def pivot_mission() -> list[MissionItem]:
    """Home, 3 m east, a 90° corner 3 m north (a pivot), then RTL."""
    return [raw_item(0, 16), raw_item(1, 16, 3.0), raw_item(2, 16, 3.0, 3.0, p1=1.0),
            raw_item(3, 20, frame=2)]


async def scenario(port: int, live: LiveVehicle) -> dict[str, object]:
    config = mavsdk.Configuration.create_with_component_type(mavsdk.ComponentType.GROUND_STATION)
    out: dict[str, object] = {}
    async with mavsdk.Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpout://127.0.0.1:{port}")
        system = await sdk.first_autopilot(timeout_s=10.0)
        assert system is not None
        mission, action, param = MissionRawAsync(system), ActionAsync(system), ParamAsync(system)
        await mission.upload_mission(pivot_mission())
        out["downloaded"] = [(i.seq, i.command, i.x, i.y) for i in await mission.download_mission()]
        await action.arm()
        await mission.start_mission()
        out["after_start"] = (live.vehicle.mode, live.vehicle.mission_started)
        await action.hold()
        out["after_hold"] = live.vehicle.mode
        await action.return_to_launch()
        out["after_rtl"] = live.vehicle.mode
        await param.set_param_float("GAIN_KX", 1.5)
        out["kx"] = await param.get_param_float("GAIN_KX")
        try:
            await param.set_param_float("LOOP_RATE_HZ", 500.0)
            out["locked"] = "accepted"
        except Exception as exc:
            out["locked"] = type(exc).__name__
        await action.disarm()
    return out


def test_mavsdk_mission_raw_action_and_param() -> None:
    plans = []
    live = LiveVehicle()
    live.vehicle.params = ParameterServer(load_config(), live.vehicle.outbox.append,
                                          live.vehicle.say, lambda plan, new: plans.append(plan))
    try:
        out = asyncio.run(asyncio.wait_for(scenario(live.port, live), 60))
    finally:
        live.close()
    sent = [(i.seq, i.command, i.x, i.y) for i in pivot_mission()]
    assert out["downloaded"] == sent
    assert out["after_start"] == (RoverMode.AUTO, 1)
    assert out["after_hold"] is RoverMode.HOLD and out["after_rtl"] is RoverMode.RTL
    assert out["kx"] == pytest.approx(1.5) and len(plans) == 1
    assert out["locked"] != "accepted"
    assert not live.vehicle.armed and live.link.stats["handler_error"] == 0

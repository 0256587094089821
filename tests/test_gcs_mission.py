"""The mission protocol, vehicle side (issue 14 step 2, devguide services/mission.md): upload,
download, clear, legacy messages, re-requests, timeouts, refusals that keep the old mission,
against a scripted pymavlink ground station over real UDP on 127.0.0.1."""

from __future__ import annotations

import math
from collections.abc import Iterator

import pytest

from daemon.gcs.mission_items import DelayStep, ReturnStep, WaypointStep
from drivers.mavlink.wire import mavlink
from tests.gcs_bench import FRAME, ORIGIN, Bench, of, texts

M = mavlink
WP, SPEED, RTL, DELAY = (M.MAV_CMD_NAV_WAYPOINT, M.MAV_CMD_DO_CHANGE_SPEED,
                         M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_NAV_DELAY)
REL = M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


@pytest.fixture
def bench() -> Iterator[Bench]:
    b = Bench()
    yield b
    b.close()


def latlon(east_m: float, north_m: float) -> tuple[int, int]:
    lat, lon, _ = FRAME.to_geodetic(east_m, north_m, 0.0)
    return round(lat * 1e7), round(lon * 1e7)


def item(seq: int, command: int = WP, east_m: float = 0.0, north_m: float = 0.0,
         params: tuple[float, float, float, float] = (0, 0, 0, 0), frame: int = REL,
         legacy: bool = False) -> object:
    lat, lon = latlon(east_m, north_m)
    if legacy:
        return M.MAVLink_mission_item_message(1, 1, seq, frame, command, 0, 1, *params,
                                              lat * 1e-7, lon * 1e-7, 0.0, 0)
    return M.MAVLink_mission_item_int_message(1, 1, seq, frame, command, 0, 1, *params,
                                              lat, lon, 0.0, 0)


def square_with_pivot() -> list[object]:
    """Home, 4 m east, a 90° corner (pivot) 4 m north with a 2 s hold, slower, delay, RTL."""
    return [item(0), item(1, east_m=4.0), item(2, SPEED, params=(1, 0.3, -1, 0), frame=2),
            item(3, east_m=4.0, north_m=4.0, params=(2.0, 0.1, 0, math.nan)),
            item(4, DELAY, params=(1.5, -1, -1, -1), frame=2), item(5, RTL, frame=2)]


def upload(bench: Bench, items: list[object], answer: dict[int, object] | None = None) -> int:
    """Answer each request with its item (or `answer[seq]`); the final MISSION_ACK type."""
    bench.send(M.MAVLink_mission_count_message(1, 1, len(items), 0))
    while True:
        got = bench.pump(lambda new: bool(of("MISSION_REQUEST_INT", new) + of(
            "MISSION_REQUEST", new) + of("MISSION_ACK", new)), sim_s=3.0)
        acks = of("MISSION_ACK", got)
        if acks:
            bench.drain()
            return acks[0].type
        req = (of("MISSION_REQUEST_INT", got) + of("MISSION_REQUEST", got))[-1]
        assert (req.target_system, req.target_component) == (
            bench.client.mav.srcSystem, bench.client.mav.srcComponent)
        bench.send((answer or {}).pop(req.seq, None) or items[req.seq])


def test_upload_download_and_steps_in_the_local_frame(bench: Bench) -> None:
    items = square_with_pivot()
    assert upload(bench, items) == M.MAV_MISSION_ACCEPTED
    assert bench.vehicle.mission_state == M.MISSION_STATE_NOT_STARTED
    bench.send(M.MAVLink_mission_request_list_message(1, 1, 0))
    assert bench.reply("MISSION_COUNT").count == 6
    for seq, sent in enumerate(items):
        bench.send(M.MAVLink_mission_request_int_message(1, 1, seq, 0))
        back = bench.reply("MISSION_ITEM_INT", seq=seq)
        assert (back.command, back.x, back.y) == (sent.command, sent.x, sent.y)
    steps = bench.vehicle.steps()
    assert [type(s) for s in steps] == [WaypointStep, WaypointStep, DelayStep, ReturnStep]
    first, corner = steps[0], steps[1]
    assert (first.x_m, first.y_m) == (pytest.approx(4.0, abs=0.01), pytest.approx(0, abs=0.01))
    assert first.hold_s is None and first.speed_mps is None
    assert (corner.x_m, corner.y_m, corner.hold_s) == (pytest.approx(4.0, abs=0.01),
                                                        pytest.approx(4.0, abs=0.01), 2.0)
    assert corner.speed_mps == 0.3 and corner.acceptance_radius_m == pytest.approx(0.1)


def test_legacy_mission_item_and_mission_request(bench: Bench) -> None:
    items = [item(0, legacy=True), item(1, east_m=2.0, legacy=True)]
    bench.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
    assert bench.reply("MISSION_REQUEST_INT", seq=0)
    bench.send(items[0])
    assert bench.reply("MISSION_REQUEST", seq=1)  # it answered with MISSION_ITEM: so do we
    bench.send(items[1])
    assert bench.reply("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    bench.send(M.MAVLink_mission_request_message(1, 1, 1, 0))
    back = bench.reply("MISSION_ITEM", seq=1)
    assert back.x == pytest.approx(items[1].x, abs=1e-5)  # float32 degrees: ±0.4 m


def test_out_of_order_and_duplicate_items_are_requested_again(bench: Bench) -> None:
    items = square_with_pivot()
    answer = {1: items[2], 3: items[1]}  # item 2 when 1 is asked, then a duplicate of 1
    assert upload(bench, items, answer) == M.MAV_MISSION_ACCEPTED
    seqs = [m.seq for m in of("MISSION_REQUEST_INT", bench.heard)]
    assert seqs == [0, 1, 1, 2, 3, 3, 4, 5]
    assert len(bench.vehicle.mission.items) == 6


def test_timeouts_re_request_then_cancel_leaving_the_old_mission(bench: Bench) -> None:
    assert upload(bench, square_with_pivot()) == M.MAV_MISSION_ACCEPTED
    before = bench.vehicle.mission.items
    bench.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    assert bench.reply("MISSION_REQUEST_INT", seq=0)
    bench.send(item(0))
    heard = bench.pump(lambda new: bool(of("MISSION_ACK", new)), sim_s=5.0)
    requests = [m.seq for m in of("MISSION_REQUEST_INT", heard)]
    assert requests == [1] * 6  # the request and 5 retries, 250 ms apart
    assert of("MISSION_ACK", heard)[0].type == M.MAV_MISSION_OPERATION_CANCELLED
    assert bench.vehicle.mission.items == before


@pytest.mark.parametrize(("bad", "result", "text"), [
    (item(2, M.MAV_CMD_NAV_LOITER_UNLIM), M.MAV_MISSION_UNSUPPORTED, "NAV_LOITER_UNLIM"),
    (item(2, M.MAV_CMD_DO_SET_SERVO, frame=2), M.MAV_MISSION_UNSUPPORTED, "DO_SET_SERVO"),
    (M.MAVLink_mission_item_message(1, 1, 2, 3, WP, 0, 1, 0, 0, 0, 0, math.nan, 11.575, 0, 0),
     M.MAV_MISSION_INVALID_PARAM5_X, "latitude"),
    (M.MAVLink_mission_item_int_message(1, 1, 2, REL, WP, 0, 1, 0, 0, 0, 0, 950_000_000,
                                        115_750_000, 0, 0), M.MAV_MISSION_INVALID_PARAM5_X,
     "latitude"),
    (M.MAVLink_mission_item_int_message(1, 1, 2, REL, WP, 0, 1, 0, 0, 0, 0, 481_370_000,
                                        1_900_000_000, 0, 0), M.MAV_MISSION_INVALID_PARAM6_Y,
     "longitude"),
    (item(2, east_m=150_000.0), M.MAV_MISSION_INVALID_PARAM5_X, "from home"),
    (item(2, params=(math.nan, 0, 0, 0)), M.MAV_MISSION_INVALID_PARAM1, "hold"),
    (item(2, SPEED, params=(1, 40.0, -1, 0), frame=2), M.MAV_MISSION_INVALID_PARAM2, "speed"),
    (item(2, frame=M.MAV_FRAME_BODY_FRD), M.MAV_MISSION_UNSUPPORTED_FRAME, "frame"),
])
def test_refused_items_name_themselves_and_keep_the_old_mission(
        bench: Bench, bad: object, result: int, text: str) -> None:
    assert upload(bench, square_with_pivot()) == M.MAV_MISSION_ACCEPTED
    before = bench.vehicle.mission.items
    assert upload(bench, [item(0), item(1, east_m=1.0), bad, item(3)]) == result
    said = texts(bench.heard)
    assert any(text in t and "item 2" in t for t in said), said
    assert bench.vehicle.mission.items == before


def test_ten_thousand_items_fence_and_rally_are_refused(bench: Bench) -> None:
    bench.send(M.MAVLink_mission_count_message(1, 1, 10_000, 0))
    assert bench.reply("MISSION_ACK").type == M.MAV_MISSION_NO_SPACE
    for kind in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
        bench.send(M.MAVLink_mission_count_message(1, 1, 3, kind))
        ack = bench.reply("MISSION_ACK", mission_type=kind)
        assert ack.type == M.MAV_MISSION_UNSUPPORTED
        bench.send(M.MAVLink_mission_request_list_message(1, 1, kind))
        assert bench.reply("MISSION_COUNT", mission_type=kind).count == 0


def test_missing_sequence_numbers_never_complete(bench: Bench) -> None:
    """A client that skips item 1 (sends 0, 2, 3) is asked for 1 until it gives up."""
    items = [item(0), item(1, east_m=1.0), item(2, east_m=2.0)]
    answer = {1: items[2]}
    bench.send(M.MAVLink_mission_count_message(1, 1, 3, 0))
    bench.reply("MISSION_REQUEST_INT", seq=0)
    bench.send(items[0])
    for _ in range(6):
        bench.reply("MISSION_REQUEST_INT", seq=1)
        bench.send(answer.get(1, items[2]))
    assert bench.reply("MISSION_ACK", sim_s=3.0).type == M.MAV_MISSION_OPERATION_CANCELLED
    assert bench.vehicle.mission.items == ()


def test_count_zero_and_clear_all_clear(bench: Bench) -> None:
    assert upload(bench, square_with_pivot()) == M.MAV_MISSION_ACCEPTED
    bench.send(M.MAVLink_mission_clear_all_message(1, 1, 0))
    assert bench.reply("MISSION_ACK").type == M.MAV_MISSION_ACCEPTED
    assert bench.vehicle.mission.items == ()
    assert upload(bench, square_with_pivot()) == M.MAV_MISSION_ACCEPTED
    assert upload(bench, []) == M.MAV_MISSION_ACCEPTED
    assert bench.vehicle.mission_state == M.MISSION_STATE_NO_MISSION


def test_a_second_client_cannot_interleave_an_upload(bench: Bench) -> None:
    from drivers.mavlink.wire import mavutil
    port = bench.link.local_address[1]
    other = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255,
                                       source_component=230)
    try:
        bench.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
        bench.reply("MISSION_REQUEST_INT", seq=0)
        other.mav.send(M.MAVLink_mission_count_message(1, 1, 2, 0))
        bench.pump(sim_s=0.05)
        denied = [m for m in of("MISSION_ACK", bench.heard) if m.target_system == 255]
        assert denied and denied[0].type == M.MAV_MISSION_DENIED
        bench.send(item(0))
        bench.reply("MISSION_REQUEST_INT", seq=1)
        bench.send(item(1, east_m=1.0))
        assert bench.reply("MISSION_ACK", target_system=245).type == M.MAV_MISSION_ACCEPTED
    finally:
        other.close()


def test_mission_current_reports_total_and_state(bench: Bench) -> None:
    assert upload(bench, square_with_pivot()) == M.MAV_MISSION_ACCEPTED
    current = bench.reply("MISSION_CURRENT", sim_s=1.5, mission_state=M.MISSION_STATE_NOT_STARTED)
    assert (current.seq, current.total) == (1, 5)
    bench.vehicle.reached(1)
    assert bench.reply("MISSION_ITEM_REACHED").seq == 1
    bench.vehicle.completed()
    assert bench.reply("MISSION_CURRENT", mission_state=M.MISSION_STATE_COMPLETE)
    assert ORIGIN  # home is item 0: the vehicle's own position here

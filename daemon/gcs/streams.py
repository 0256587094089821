"""Which telemetry messages go out how often: SET_MESSAGE_INTERVAL (MAVSDK) and
REQUEST_DATA_STREAM (MAVProxy, QGroundControl's APM plugin) both land here (pure).

Intervals are per message id; REQUEST_DATA_STREAM's groups are ArduPilot's (GCS_Common.cpp:
EXTENDED_STATUS carries SYS_STATUS, GPS_RAW_INT, MISSION_CURRENT, NAV_CONTROLLER_OUTPUT;
POSITION GLOBAL_POSITION_INT and LOCAL_POSITION_NED; EXTRA1 ATTITUDE). A message is sent at
most at `MAX_RATE_HZ`: a crafted request for 1 MHz must not flood the link.
"""

from __future__ import annotations

import math

from drivers.mavlink.wire import mavlink

MAX_RATE_HZ = 50.0

HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
SYS_STATUS = mavlink.MAVLINK_MSG_ID_SYS_STATUS
GPS_RAW_INT = mavlink.MAVLINK_MSG_ID_GPS_RAW_INT
ATTITUDE = mavlink.MAVLINK_MSG_ID_ATTITUDE
GLOBAL_POSITION_INT = mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MISSION_CURRENT = mavlink.MAVLINK_MSG_ID_MISSION_CURRENT
NAV_CONTROLLER_OUTPUT = mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT
NAMED_VALUE_FLOAT = mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT
HOME_POSITION = mavlink.MAVLINK_MSG_ID_HOME_POSITION
AUTOPILOT_VERSION = mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION

DEFAULT_INTERVALS_S: dict[int, float] = {
    HEARTBEAT: 1.0, SYS_STATUS: 1.0, GPS_RAW_INT: 1.0, ATTITUDE: 1.0,
    GLOBAL_POSITION_INT: 1.0, LOCAL_POSITION_NED: 1.0, MISSION_CURRENT: 1.0,
    NAV_CONTROLLER_OUTPUT: 1.0, NAMED_VALUE_FLOAT: 1.0, HOME_POSITION: 0.0,
}
"""Interval per streamable message; 0: only on request."""

DATA_STREAMS: dict[int, tuple[int, ...]] = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: (GPS_RAW_INT,),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (SYS_STATUS, GPS_RAW_INT, MISSION_CURRENT,
                                              NAV_CONTROLLER_OUTPUT),
    mavlink.MAV_DATA_STREAM_POSITION: (GLOBAL_POSITION_INT, LOCAL_POSITION_NED),
    mavlink.MAV_DATA_STREAM_EXTRA1: (ATTITUDE,),
    mavlink.MAV_DATA_STREAM_EXTRA3: (NAMED_VALUE_FLOAT,),
}


class Streams:
    """Per-message interval and next due time on the injected clock."""

    def __init__(self) -> None:
        self.interval_s = dict(DEFAULT_INTERVALS_S)
        self._next_s: dict[int, float] = dict.fromkeys(self.interval_s, 0.0)

    def knows(self, msg_id: int) -> bool:
        return msg_id in self.interval_s and msg_id != HEARTBEAT

    def set_interval(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL: −1 off, 0 default, else µs. False for a message we do not
        stream or a value that is not an interval."""
        if not self.knows(msg_id) or not math.isfinite(interval_us):
            return False
        self._next_s[msg_id] = 0.0  # the new rate starts now, not at the old schedule's turn
        if interval_us == -1:
            self.interval_s[msg_id] = 0.0
        elif interval_us == 0:
            self.interval_s[msg_id] = DEFAULT_INTERVALS_S[msg_id]
        elif interval_us > 0:
            self.interval_s[msg_id] = max(interval_us * 1e-6, 1.0 / MAX_RATE_HZ)
        else:
            return False
        return True

    def request_data_stream(self, stream_id: int, rate_hz: int, start: bool) -> None:
        """REQUEST_DATA_STREAM: a group (or ALL) at `rate_hz`, or stopped."""
        ids = (sorted({i for g in DATA_STREAMS.values() for i in g})
               if stream_id == mavlink.MAV_DATA_STREAM_ALL else DATA_STREAMS.get(stream_id, ()))
        for msg_id in ids:
            self._next_s[msg_id] = 0.0
            on = start and rate_hz > 0
            self.interval_s[msg_id] = 1.0 / min(rate_hz, MAX_RATE_HZ) if on else 0.0

    def due(self, now_s: float) -> list[int]:
        """The messages whose interval elapsed; each is scheduled one interval on."""
        out = []
        for msg_id, interval in self.interval_s.items():
            if interval > 0 and now_s >= self._next_s[msg_id]:
                out.append(msg_id)
                # from the due time, so rates hold; re-anchored after a gap
                nxt = self._next_s[msg_id] + interval
                self._next_s[msg_id] = nxt if nxt > now_s else now_s + interval
        return out

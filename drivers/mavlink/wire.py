"""The one place that imports pymavlink, so that MAVLink 2 is selected before mavutil loads.

pymavlink chooses its wire protocol when ``mavutil`` is first imported, from the mere
*presence* of MAVLINK20 in the environment (any value, even "0", selects MAVLink 2). Every
module of ours imports ``mavutil`` and the dialect from here. If something imported mavutil
earlier without MAVLINK20, the dialect is reloaded as MAVLink 2. A MAVLink 2 parser also
accepts MAVLink 1 frames (magic 0xFE).

pymavlink skips CRC checks when MAV_IGNORE_CRC is set to any non-empty string; input from
outside is untrusted, so CRC checking is forced back on.
"""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
    mavutil.set_dialect(mavutil.current_dialect)

mavlink = mavutil.mavlink
mavlink.MAVLINK_IGNORE_CRC = 0

__all__ = ["mavlink", "mavutil"]

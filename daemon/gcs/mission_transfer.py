"""The mission protocol, vehicle side (devguide `services/mission.md`); pure, clock injected.

Upload: MISSION_COUNT → we request each item in turn (MISSION_REQUEST_INT, or the legacy
MISSION_REQUEST once the client answered with a MISSION_ITEM) → MISSION_ACK. An item that
arrives out of order, or twice, is answered by requesting the one expected; an item not
received within `item_timeout_s` is requested again, at most `retries` times, and then the
transfer is cancelled (MAV_MISSION_OPERATION_CANCELLED). Every item is checked on arrival
(daemon/gcs/mission_items.py): a refusal ACKs its error, says why in a STATUSTEXT, and the
mission held before stays. Only a complete, checked upload replaces it. COUNT 0 clears.
Download: MISSION_REQUEST_LIST → MISSION_COUNT; each request → its item. Fence and rally
types: uploads answered MAV_MISSION_UNSUPPORTED, downloads with count 0.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from daemon.gcs.mission_items import MAX_ITEMS, Item, check_item, item_of
from drivers.mavlink.wire import mavlink

MISSION = mavlink.MAV_MISSION_TYPE_MISSION
ITEM_TIMEOUT_S = 0.25
FIRST_TIMEOUT_S = 1.5
RETRIES = 5

Send = Callable[[Any], None]
Say = Callable[[str, int], None]


@dataclass
class _Upload:
    peer: tuple[int, int]
    count: int
    items: list[Item] = field(default_factory=list)
    legacy: bool = False
    deadline_s: float = 0.0
    tries: int = 0


class MissionServer:
    """Holds the mission and runs transfers; `send` queues a message, `say` a STATUSTEXT."""

    def __init__(self, send: Send, say: Say, max_speed_mps: Callable[[], float],
                 item_timeout_s: float = ITEM_TIMEOUT_S, retries: int = RETRIES) -> None:
        self.items: tuple[Item, ...] = ()
        self.version = 0  # counts accepted uploads and clears: the loop sees a new mission
        self.refused = 0
        self._send = send
        self._say = say
        self._max_speed = max_speed_mps
        self._timeout_s = item_timeout_s
        self._retries = retries
        self._upload: _Upload | None = None

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    # ---- messages in ------------------------------------------------------------------

    def handle(self, msg: Any, now_s: float) -> None:
        kind = msg.get_type()
        peer = (msg.get_srcSystem(), msg.get_srcComponent())
        mission_type = getattr(msg, "mission_type", MISSION)
        if kind == "MISSION_COUNT":
            self._count(peer, msg.count, mission_type, now_s)
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            self._item(peer, msg, now_s)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self._download_item(peer, msg.seq, mission_type, kind == "MISSION_REQUEST")
        elif kind == "MISSION_REQUEST_LIST":
            n = len(self.items) if mission_type == MISSION else 0
            self._send(mavlink.MAVLink_mission_count_message(*peer, n, mission_type))
        elif kind == "MISSION_CLEAR_ALL":
            self._clear(peer, mission_type)

    def tick(self, now_s: float) -> None:
        """Re-request an overdue item; give up after the retries."""
        up = self._upload
        if up is None or now_s < up.deadline_s:
            return
        if up.tries >= self._retries:
            self._end(mavlink.MAV_MISSION_OPERATION_CANCELLED, "Mission upload timed out")
            return
        up.tries += 1
        self._request(up, now_s)

    # ---- upload -----------------------------------------------------------------------

    def _count(self, peer: tuple[int, int], count: int, mission_type: int, now_s: float) -> None:
        if mission_type != MISSION:
            self._ack(peer, mavlink.MAV_MISSION_UNSUPPORTED, mission_type)
            return
        if self._upload is not None and self._upload.peer != peer:
            self._ack(peer, mavlink.MAV_MISSION_DENIED)  # another client is uploading
            return
        self._upload = None
        if count == 0:
            self._replace(())
            self._ack(peer, mavlink.MAV_MISSION_ACCEPTED)
            return
        if count > MAX_ITEMS:
            self.refused += 1
            self._say(f"Mission of {count} items refused: at most {MAX_ITEMS}",
                      mavlink.MAV_SEVERITY_WARNING)
            self._ack(peer, mavlink.MAV_MISSION_NO_SPACE)
            return
        self._upload = _Upload(peer, count)
        self._request(self._upload, now_s, FIRST_TIMEOUT_S)

    def _item(self, peer: tuple[int, int], msg: Any, now_s: float) -> None:
        up = self._upload
        if up is None or up.peer != peer:
            return  # not asked for: an echo of a finished transfer, or someone else's
        if getattr(msg, "mission_type", MISSION) != MISSION:
            self._end(mavlink.MAV_MISSION_UNSUPPORTED, "Mission item of another type")
            return
        up.legacy = msg.get_type() == "MISSION_ITEM"
        if msg.seq != len(up.items):
            self._request(up, now_s)  # out of order or a duplicate: ask for the expected one
            return
        item = item_of(msg)
        refusal = check_item(item, up.items[0] if up.items else None, self._max_speed())
        if refusal is not None:
            self._end(refusal.result, refusal.text)
            return
        up.items.append(item)
        up.tries = 0
        if len(up.items) < up.count:
            self._request(up, now_s)
            return
        self._upload = None
        self._replace(tuple(up.items))
        self._ack(up.peer, mavlink.MAV_MISSION_ACCEPTED)

    def _request(self, up: _Upload, now_s: float, timeout_s: float | None = None) -> None:
        seq = len(up.items)
        kind = (mavlink.MAVLink_mission_request_message if up.legacy
                else mavlink.MAVLink_mission_request_int_message)
        self._send(kind(*up.peer, seq, MISSION))
        up.deadline_s = now_s + (self._timeout_s if timeout_s is None else timeout_s)

    def _end(self, result: int, text: str) -> None:
        """Cancel the upload with `result`; the mission held before stays."""
        up = self._upload
        self._upload = None
        if up is None:
            return
        self.refused += 1
        self._say(text, mavlink.MAV_SEVERITY_WARNING)
        self._ack(up.peer, result)

    def _replace(self, items: tuple[Item, ...]) -> None:
        self.items = items
        self.version += 1

    def _clear(self, peer: tuple[int, int], mission_type: int) -> None:
        if mission_type == MISSION:
            self._upload = None
            self._replace(())
        self._ack(peer, mavlink.MAV_MISSION_ACCEPTED, mission_type)

    # ---- download ---------------------------------------------------------------------

    def _download_item(self, peer: tuple[int, int], seq: int, mission_type: int,
                       legacy: bool) -> None:
        if mission_type != MISSION or not 0 <= seq < len(self.items):
            self._ack(peer, mavlink.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        item = self.items[seq]
        self._send(item.as_item(peer) if legacy else item.as_item_int(peer))

    def _ack(self, peer: tuple[int, int], result: int, mission_type: int = MISSION) -> None:
        self._send(mavlink.MAVLink_mission_ack_message(*peer, result, mission_type))

"""A scripted ground station (pymavlink, MAVSDK's ids 245/190) against the GCS link over real
UDP on 127.0.0.1. The vehicle's clock is the test's: `pump` polls the link, steps the clock
and collects what the client hears until a condition holds."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from daemon.gcs.link import GcsLink
from daemon.gcs.params import ParameterServer
from daemon.gcs.snapshot import GnssView, Pose, VehicleSnapshot, VirtualModelView
from daemon.gcs.vehicle import GcsSettings, GcsVehicle
from drivers.mavlink.codec import MavlinkCodec
from drivers.mavlink.geodesy import LocalTangentPlane
from drivers.mavlink.wire import mavlink, mavutil

ORIGIN = (48.137, 11.575, 520.0)
FRAME = LocalTangentPlane.at(*ORIGIN)
GCS = (245, 190)

READY = VehicleSnapshot(
    t_s=0.0, drives_enabled=True, gnss=GnssView(*ORIGIN, mavlink.GPS_FIX_TYPE_RTK_FIXED, 20,
                                                0.02),
    imu_ok=True, estimator_converged=True, supervisor_state="ready",
    pose=Pose(0.0, 0.0, 0.0), frame=FRAME, model=VirtualModelView(0.01, 0.0, 0.52))
NOT_READY = replace(READY, gnss=None, estimator_converged=False)


class Bench:
    def __init__(self, snap: VehicleSnapshot = READY, params: ParameterServer | None = None,
                 key: bytes | None = None, settings: GcsSettings | None = None,
                 client_key: bytes | None = None, gcs: tuple[int, int] = GCS) -> None:
        self.snap = snap
        self.vehicle = GcsVehicle(settings or GcsSettings(), params)
        self.link = GcsLink("udpin:127.0.0.1:0", self.vehicle, MavlinkCodec(1, 1, key))
        port = self.link.local_address[1]
        self.client = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}",
                                                 source_system=gcs[0], source_component=gcs[1])
        if client_key is not None:
            self.client.setup_signing(client_key, sign_outgoing=True)
        self.heard: list[Any] = []
        self._unread: list[Any] = []

    @property
    def t_s(self) -> float:
        return self.snap.t_s

    def send(self, msg: Any) -> None:
        self.client.mav.send(msg)

    def command(self, command: int, *params: float) -> None:
        p = [*params, *[0.0] * (7 - len(params))]
        self.send(mavlink.MAVLink_command_long_message(1, 1, command, 0, *p))

    def pump(self, until: Callable[[list[Any]], bool] | None = None, sim_s: float = 1.0,
             step_s: float = 0.01, wall_s: float = 5.0) -> list[Any]:
        """Poll the vehicle in `step_s` steps of its clock for up to `sim_s` (and `wall_s` of
        real time) or until `until(new)`; returns what the client heard meanwhile."""
        new: list[Any] = []
        end_sim, end_wall = self.t_s + sim_s, time.monotonic() + wall_s
        while self.t_s < end_sim and time.monotonic() < end_wall:
            self.link.poll(self.snap)
            time.sleep(0.0005)
            while (m := self.client.recv_match(blocking=False)) is not None:
                if m.get_type() != "BAD_DATA":
                    new.append(m)
            if until is not None and until(new):
                break
            self.snap = replace(self.snap, t_s=round(self.t_s + step_s, 9))
        self.heard += new
        self._unread += new
        assert self.link.stats["handler_error"] == 0
        return new

    def reply(self, kind: str, sim_s: float = 1.0, **fields: object) -> Any:
        """The first `kind` message (with these field values) not yet taken by a `reply`,
        waiting up to `sim_s` for it."""
        def match(m: Any) -> bool:
            return m.get_type() == kind and all(getattr(m, k) == v for k, v in fields.items())
        if not any(map(match, self._unread)):
            self.pump(lambda new: any(map(match, new)), sim_s)
        got = next((m for m in self._unread if match(m)), None)
        assert got is not None, f"no {kind} {fields} within {sim_s} s"
        self._unread.remove(got)
        return got

    def drain(self) -> None:
        """Forget what no `reply` took yet."""
        self._unread.clear()

    def close(self) -> None:
        self.client.close()
        self.link.close()


def of(kind: str, messages: list[Any]) -> list[Any]:
    return [m for m in messages if m.get_type() == kind]


def texts(messages: list[Any]) -> list[str]:
    return [m.text for m in of("STATUSTEXT", messages)]


class LiveVehicle:
    """The GCS link served in real time on its own thread (for real clients: MAVSDK,
    MAVProxy), the vehicle standing ready at the origin."""

    def __init__(self, snap: VehicleSnapshot = READY, params: ParameterServer | None = None,
                 settings: GcsSettings | None = None, connection: str = "udpin:127.0.0.1:0"
                 ) -> None:
        import threading
        self.vehicle = GcsVehicle(settings or GcsSettings(), params)
        self.link = GcsLink(connection, self.vehicle, MavlinkCodec(1, 1))
        self.snap = snap
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    @property
    def port(self) -> int:
        return self.link.local_address[1]

    def _serve(self) -> None:
        t0 = time.monotonic()
        while not self._stop.wait(0.005):
            self.link.poll(replace(self.snap, t_s=time.monotonic() - t0))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)
        self.link.close()

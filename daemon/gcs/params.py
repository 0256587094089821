"""Settings as MAVLink parameters: PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET.

A PARAM_SET is a reload of one key: the running settings with that key changed are
validated by the schema (daemon/config/schema.py) and planned by the same live/locked rules
as a SIGHUP (daemon/reload/rules.py `plan_reload`); an accepted plan is handed to the loop
like a reload's (`on_plan`), and PARAM_VALUE echoes the new value. A locked or invalid value
is echoed back with the value running and a STATUSTEXT saying why. Values are not written to
the config file: a restart runs the file's (ArduPilot would save them; here the file is the
one source, edit it to keep a tuning).

Names are at most 16 characters (PARAM_VALUE.param_id). Integers travel as float values with
type INT32 (ArduPilot's convention, no bytewise encoding). The table lists the live keys and a
few locked ones a ground station shows; a key of a form not running (gains given as dynamics,
say) is not offered.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

from pydantic import ValidationError

from daemon.config.schema import CrawlerdConfig
from daemon.reload.rules import Plan, Refused, flatten, plan_reload
from drivers.mavlink.wire import mavlink

PARAMETERS: dict[str, str] = {
    "GAIN_KX": "controller.gains.kx",
    "GAIN_KY": "controller.gains.ky",
    "GAIN_KTHETA": "controller.gains.ktheta",
    "GAIN_TAU_S": "controller.gains.time_constant_s",
    "GAIN_DAMPING": "controller.gains.damping",
    "GAIN_WN_RADPS": "controller.gains.natural_frequency_radps",
    "GAIN_V_NOM_MPS": "controller.gains.nominal_speed_mps",
    "PP_LOOK_T_S": "controller.pure_pursuit.lookahead_time_s",
    "PP_LOOK_MIN_M": "controller.pure_pursuit.min_lookahead_m",
    "PP_LOOK_MAX_M": "controller.pure_pursuit.max_lookahead_m",
    "PP_ALONG_GAIN": "controller.pure_pursuit.along_track_gain_per_s",
    "LIM_SPEED_MPS": "limits.max_speed_mps",
    "LIM_ACCEL_MPS2": "limits.max_accel_mps2",
    "EKF_ODOM_SIG": "estimator.filter.odometry_sigma_m_per_rtm",
    "EKF_HDG_SIG": "estimator.filter.heading_sigma_rad_per_rtm",
    "EKF_SPD_WALK": "estimator.filter.speed_ratio_walk_per_rts",
    "EKF_ITRD_WALK": "estimator.filter.inverse_tread_walk_per_m_rts",
    "EKF_ICR_WALK": "estimator.filter.icr_ratio_walk_per_rts",
    "EKF_GATE_P": "estimator.filter.gate_probability",
    "EKF_YAW_SIG": "estimator.filter.yaw_model_sigma_ratio",
    "EKF_MAX_REJ": "estimator.filter.max_consecutive_rejections",
    "EKF_FLOAT_SCL": "estimator.filter.float_sigma_scale",
    "EKF_GYR_SCL_SIG": "estimator.filter.initial_gyro_scale_sigma",
    "IMU_GYR_NSD": "estimator.imu.gyro_noise_density_radps_per_rthz",
    "IMU_GYR_BIAS": "estimator.imu.gyro_bias_sigma_radps",
    "IMU_GYR_WALK": "estimator.imu.gyro_bias_walk_radps_per_rts",
    "DIR_POS_GAIN": "estimator.direct.position_gain",
    "DIR_HDG_GAIN": "estimator.direct.heading_gain",
    "DIR_BIAS_GAIN": "estimator.direct.gyro_bias_gain",
    # locked (refused on PARAM_SET with the reason), shown for reference
    "LOOP_RATE_HZ": "loop.rate_hz",
    "VEH_TREAD_M": "vehicle.tread_m",
}

Send = Callable[[Any], None]
Say = Callable[[str, int], None]


def with_key(config: CrawlerdConfig, key: str, value: object) -> CrawlerdConfig:
    """`config` with one leaf changed: the leaf's section is validated by its own model and
    the sections above are copied around it, each one's cross-field checks run again. A
    whole-config validation took 0.5 ms (and 4 ms on a busy host); this, tens of µs."""
    *path, leaf = key.split(".")
    chain: list[Any] = [config]
    for part in path:
        chain.append(getattr(chain[-1], part))
    section = chain[-1]
    new = type(section).model_validate({**section.model_dump(), leaf: value})
    for parent, name in zip(reversed(chain[:-1]), reversed(path), strict=True):
        new = parent.model_copy(update={name: new})
        for check in type(new).__pydantic_decorators__.model_validators.values():
            if check.info.mode == "after":
                check.func(new)
    return new


class ParameterServer:
    """The parameter table over the running settings; `on_plan` takes accepted plans."""

    def __init__(self, running: CrawlerdConfig, send: Send, say: Say,
                 on_plan: Callable[[Plan, CrawlerdConfig], None],
                 started: CrawlerdConfig | None = None) -> None:
        self.running = running
        self.started = started or running
        self.accepted = self.refused = 0
        self._send, self._say, self._on_plan = send, say, on_plan
        self._values = self._flat(running)
        self._names = [n for n, key in PARAMETERS.items() if key in self._values]

    @staticmethod
    def _flat(config: CrawlerdConfig) -> dict[str, float | int]:
        """The numeric values of the table's keys present in `config`."""
        present = dict(flatten(config.model_dump()))
        return {key: v for key in PARAMETERS.values() if isinstance(v := present.get(key),
                                                                    int | float)
                and not isinstance(v, bool)}

    @property
    def names(self) -> list[str]:
        return list(self._names)

    def value(self, name: str) -> float | int:
        return self._values[PARAMETERS[name]]

    def param_value(self, name: str) -> Any:
        value = self.value(name)
        kind = (mavlink.MAV_PARAM_TYPE_INT32 if isinstance(value, int)
                else mavlink.MAV_PARAM_TYPE_REAL32)
        return mavlink.MAVLink_param_value_message(
            name.encode(), float(value), kind, len(self._names), self._names.index(name))

    def handle(self, msg: Any) -> list[str]:
        """The names whose PARAM_VALUE to send (a list request: all, paced by the caller)."""
        kind = msg.get_type()
        if kind == "PARAM_REQUEST_LIST":
            return self.names
        if kind == "PARAM_REQUEST_READ":
            name = self._name(msg.param_id, msg.param_index)
            return [] if name is None else [name]
        if kind == "PARAM_SET":
            name = self._name(msg.param_id, -1)
            if name is not None:
                self.set(name, msg.param_value)
                return [name]
        return []

    def _name(self, param_id: str | bytes, index: int) -> str | None:
        if 0 <= index < len(self._names):
            return self._names[index]
        text = param_id.decode("ascii", "replace") if isinstance(param_id, bytes) else param_id
        text = text.rstrip("\x00")
        return text if text in self._names else None

    def set(self, name: str, value: float) -> bool:
        """Validate and plan one key; True when accepted (the echo then shows it)."""
        key = PARAMETERS[name]
        old = self.value(name)
        new_value: object = float(f"{value:.7g}")  # the float32 on the wire, as typed
        if isinstance(old, int) and math.isfinite(value) and value == int(value):
            new_value = int(value)
        try:
            new = with_key(self.running, key, new_value)
        except ValidationError as exc:
            return self._refuse(name, f"{name} {value:g} invalid: "
                                      f"{exc.errors()[0]['msg']}")
        except ValueError as exc:
            return self._refuse(name, f"{name} {value:g} invalid: {exc}")
        outcome = plan_reload(self.running, new, self.started)
        if isinstance(outcome, Refused):
            locked = "locked" if " is locked" in outcome.reasons[0] else "out of bounds"
            return self._refuse(name, f"{name} {value:g} refused: {locked}", outcome.reasons)
        self.running = new
        self._values[key] = new_value  # type: ignore[assignment]
        self.accepted += 1
        if outcome.changes:
            self._on_plan(outcome, new)
        return True

    def _refuse(self, name: str, text: str, reasons: tuple[str, ...] = ()) -> bool:
        self.refused += 1
        self._say(text, mavlink.MAV_SEVERITY_WARNING)
        for reason in reasons:
            self._say(reason, mavlink.MAV_SEVERITY_INFO)
        return False

"""The MAVLink face of the simulated vehicle: ArduSub as a GCS sees it.

MAVLink 2, sysid ``SYSID_THISMAV`` (1) / compid 1. Per link it keeps a parser,
an encoder (its own sequence numbers) and a message schedule seeded from the
``SRn_*`` stream rates (ArduSub streams without being asked), changed by
REQUEST_DATA_STREAM, SET_MESSAGE_INTERVAL and REQUEST_MESSAGE. Incoming
messages are filtered as ArduPilot routes them (a target system other than
ours or broadcast is not for us) and handled as ``GCS_MAVLINK_Sub`` does; the
decoded intent goes to the :class:`~sim_bridge.autopilot.Autopilot`.

The endpoint reads the vehicle through a small interface (see
:class:`VehicleTelemetry`), so it runs against the simulator in real time or
lockstep alike. Frames: the autopilot already speaks NED/FRD.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from manta.mavlink_signing import VehicleSigning
from manta.model import frames
from sim_bridge.autopilot import Autopilot, Mode, NavigationEstimate
from sim_bridge.autopilot.params import ParameterStore
from sim_bridge.transport import Link, Transport

FIRMWARE_VERSION = (4, 5, 7)
FIRMWARE_GIT_HASH = "6b0a5b6e"
FIRMWARE_TYPE_OFFICIAL = 255
COMPONENT_ID = 1
FORCE_ARM_MAGIC = 2989
FORCE_DISARM_MAGIC = 21196
PARAMS_PER_TICK = 40

MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_DENIED = mavlink.MAV_RESULT_DENIED
MAV_RESULT_FAILED = mavlink.MAV_RESULT_FAILED
MAV_RESULT_UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED

# MAV_DATA_STREAM id -> (SRn_ suffix, message ids in ArduPilot's order).
STREAMS = {
    mavlink.MAV_DATA_STREAM_RAW_SENSORS: (
        "RAW_SENS",
        (
            mavlink.MAVLINK_MSG_ID_RAW_IMU,
            mavlink.MAVLINK_MSG_ID_SCALED_IMU2,
            mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE,
            mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE2,
        ),
    ),
    mavlink.MAV_DATA_STREAM_EXTENDED_STATUS: (
        "EXT_STAT",
        (
            mavlink.MAVLINK_MSG_ID_SYS_STATUS,
            mavlink.MAVLINK_MSG_ID_POWER_STATUS,
            mavlink.MAVLINK_MSG_ID_MEMINFO,
            mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
            mavlink.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT,
            mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
        ),
    ),
    mavlink.MAV_DATA_STREAM_RC_CHANNELS: (
        "RC_CHAN",
        (mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, mavlink.MAVLINK_MSG_ID_RC_CHANNELS),
    ),
    mavlink.MAV_DATA_STREAM_RAW_CONTROLLER: ("RAW_CTRL", ()),
    mavlink.MAV_DATA_STREAM_POSITION: (
        "POSITION",
        (mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
    ),
    mavlink.MAV_DATA_STREAM_EXTRA1: (
        "EXTRA1",
        (mavlink.MAVLINK_MSG_ID_ATTITUDE, mavlink.MAVLINK_MSG_ID_AHRS2),
    ),
    mavlink.MAV_DATA_STREAM_EXTRA2: ("EXTRA2", (mavlink.MAVLINK_MSG_ID_VFR_HUD,)),
    mavlink.MAV_DATA_STREAM_EXTRA3: (
        "EXTRA3",
        (
            mavlink.MAVLINK_MSG_ID_AHRS,
            mavlink.MAVLINK_MSG_ID_SYSTEM_TIME,
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS,
            mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT,
            mavlink.MAVLINK_MSG_ID_VIBRATION,
        ),
    ),
}
STREAM_OF_SUFFIX = {suffix: stream for stream, (suffix, _) in STREAMS.items()}

NAMED_VALUE_NAMES = (
    "CamTilt",
    "CamPan",
    "TetherTrn",
    "Lights1",
    "Lights2",
    "PilotGain",
    "InputHold",
    "RollPitch",
)

SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mavlink.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mavlink.MAV_SYS_STATUS_AHRS
    | mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
)

CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
)

LOCAL_FRAMES = (
    mavlink.MAV_FRAME_LOCAL_NED,
    mavlink.MAV_FRAME_LOCAL_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_NED,
    mavlink.MAV_FRAME_BODY_OFFSET_NED,
    mavlink.MAV_FRAME_BODY_FRD,
)
RELATIVE_ALT_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)


@dataclass
class VehicleTelemetry:
    """The sensor values telemetry reports beyond the autopilot's estimate."""

    nav: NavigationEstimate
    accel_frd: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, -9.81]))
    water_pressure_pa: float = 101325.0
    water_temperature_c: float = 15.0
    internal_pressure_pa: float = 101325.0
    internal_temperature_c: float = 30.0
    battery_voltage: float = 16.0
    battery_current: float = 0.0


class VehicleLike:
    """What the endpoint needs of the vehicle (the simulator provides it)."""

    autopilot: Autopilot
    time: float  # seconds since boot (simulated)

    def telemetry(self) -> VehicleTelemetry:  # pragma: no cover - interface
        raise NotImplementedError

    def reboot(self) -> None:  # pragma: no cover - interface
        raise NotImplementedError


@dataclass
class LinkState:
    """Per-link state: parser/encoder, schedule, pending parameter sends."""

    link: Link
    group: int
    mav: mavlink.MAVLink
    stream_rates: dict[int, float]
    overrides: dict[int, float] = field(default_factory=dict)  # msg id -> s (<0 = off)
    next_due: dict[int, float] = field(default_factory=dict)
    param_queue: list[int] = field(default_factory=list)
    messages_received: int = 0
    bad_frames: int = 0


def _mavlink(src_system: int) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=src_system, srcComponent=COMPONENT_ID)
    mav.robust_parsing = True
    return mav


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


class MavlinkEndpoint:
    """Serves one vehicle over any number of transports."""

    def __init__(
        self,
        vehicle: VehicleLike,
        transports: Iterable[Transport] = (),
        origin: tuple[float, float, float] = (47.3977, 8.5456, 0.0),
        heartbeat_on_wall_clock: bool = False,
        emulate_startup: bool = True,
    ):
        self.vehicle = vehicle
        # A served vehicle boots as a real one does: estimate, heading and position
        # invalid for a while, arming refused until then (Autopilot.estimate).
        vehicle.autopilot.emulate_startup = emulate_startup
        self.transports: list[Transport] = list(transports)
        self.origin = origin
        self.heartbeat_on_wall_clock = heartbeat_on_wall_clock
        self.links: dict[Link, LinkState] = {}
        self._last_wall_heartbeat: dict[Link, float] = {}
        self.messages_handled = 0
        # Accepted MANUAL_CONTROL / RC_CHANNELS_OVERRIDE frames: the lockstep clock.
        self.pilot_frames = 0
        # Called right after each accepted pilot frame (lockstep steps there, so the
        # messages of one read apply in their order: frame, step, command, frame, step).
        self.on_pilot_frame: Callable[[], None] | None = None
        self.boot_wall = time.time()
        # MAVLink2 signing (SETUP_SIGNING), as ArduSub: off until a key is set.
        self.signing = VehicleSigning()
        self._handlers: dict[str, Callable] = {
            "HEARTBEAT": self._on_heartbeat,
            "MANUAL_CONTROL": self._on_manual_control,
            "RC_CHANNELS_OVERRIDE": self._on_rc_override,
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target_local,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_position_target_global,
            "SET_ATTITUDE_TARGET": self._on_attitude_target,
            "AUTOPILOT_VERSION_REQUEST": self._on_autopilot_version_request,
            "MISSION_REQUEST_LIST": self._on_mission_request_list,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
            "TIMESYNC": self._on_timesync,
            "SETUP_SIGNING": self._on_setup_signing,
        }
        self._builders: dict[int, Callable[[LinkState, VehicleTelemetry], object | None]] = {
            mavlink.MAVLINK_MSG_ID_HEARTBEAT: self._heartbeat,
            mavlink.MAVLINK_MSG_ID_SYS_STATUS: self._sys_status,
            mavlink.MAVLINK_MSG_ID_POWER_STATUS: self._power_status,
            mavlink.MAVLINK_MSG_ID_MEMINFO: self._meminfo,
            mavlink.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: self._nav_controller_output,
            mavlink.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT: self._position_target_global,
            mavlink.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT: self._named_value_floats,
            mavlink.MAVLINK_MSG_ID_RAW_IMU: self._raw_imu,
            mavlink.MAVLINK_MSG_ID_SCALED_IMU2: self._scaled_imu2,
            mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE: self._scaled_pressure,
            mavlink.MAVLINK_MSG_ID_SCALED_PRESSURE2: self._scaled_pressure2,
            mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW: self._servo_output_raw,
            mavlink.MAVLINK_MSG_ID_RC_CHANNELS: self._rc_channels,
            mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: self._global_position_int,
            mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: self._local_position_ned,
            mavlink.MAVLINK_MSG_ID_ATTITUDE: self._attitude,
            mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: self._attitude_quaternion,
            mavlink.MAVLINK_MSG_ID_AHRS2: self._ahrs2,
            mavlink.MAVLINK_MSG_ID_VFR_HUD: self._vfr_hud,
            mavlink.MAVLINK_MSG_ID_AHRS: self._ahrs,
            mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: self._system_time,
            mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: self._battery_status,
            mavlink.MAVLINK_MSG_ID_EKF_STATUS_REPORT: self._ekf_status_report,
            mavlink.MAVLINK_MSG_ID_VIBRATION: self._vibration,
            mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION: self._autopilot_version,
            mavlink.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
        }

    # ------------------------------------------------------------ plumbing
    @property
    def autopilot(self) -> Autopilot:
        return self.vehicle.autopilot

    @property
    def params(self) -> ParameterStore:
        return self.vehicle.autopilot.params

    @property
    def sysid(self) -> int:
        return int(self.params["SYSID_THISMAV"])

    @property
    def endpoints(self) -> list[str]:
        return [transport.description for transport in self.transports]

    def add_transport(self, transport: Transport) -> None:
        self.transports.append(transport)

    def close(self) -> None:
        for transport in self.transports:
            transport.close()
        self.transports.clear()
        self.links.clear()

    def _state(self, link: Link) -> LinkState:
        state = self.links.get(link)
        if state is None:
            group = min(len(self.links), 3)
            rates = {
                stream: float(self.params[f"SR{group}_{suffix}"])
                for stream, (suffix, _) in STREAMS.items()
            }
            state = LinkState(link=link, group=group, mav=_mavlink(self.sysid), stream_rates=rates)
            self.links[link] = state
        self.signing.attach(state.mav, link)
        return state

    def _interval(self, state: LinkState, msg_id: int) -> float | None:
        """Seconds between sends of ``msg_id`` on this link, None if not streamed."""
        if msg_id in state.overrides:
            value = state.overrides[msg_id]
            return None if value < 0 else value
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
            return 1.0
        for stream, (_, ids) in STREAMS.items():
            if msg_id in ids:
                rate = state.stream_rates.get(stream, 0.0)
                return 1.0 / rate if rate > 0 else None
        return None

    def _default_interval(self, state: LinkState, msg_id: int) -> float | None:
        saved = state.overrides.pop(msg_id, None)
        try:
            return self._interval(state, msg_id)
        finally:
            if saved is not None:
                state.overrides[msg_id] = saved

    def _send(self, state: LinkState, msg) -> None:
        if msg is None:
            return
        try:
            state.link.send(msg.pack(state.mav))
        except (mavlink.MAVError, ValueError, TypeError, OverflowError, AttributeError):
            pass

    def _broadcast(self, build: Callable[[LinkState], object]) -> None:
        for state in list(self.links.values()):
            self._send(state, build(state))

    def poll(self, timeout: float = 0.0) -> int:
        """Read every transport once, handle what arrived; returns messages handled."""
        count = 0
        for transport in self.transports:
            for link, data in transport.poll(timeout if count == 0 else 0.0):
                count += self.receive(link, data)
            # A TCP client or a push target is served from the moment it exists.
            for link in transport.links:
                self._state(link)
        for link in [link for link in self.links if link.closed]:
            del self.links[link]
        return count

    def receive(self, link: Link, data: bytes) -> int:
        state = self._state(link)
        try:
            messages = state.mav.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a corrupt stream must not stop the vehicle
            state.mav = _mavlink(self.sysid)
            state.bad_frames += 1
            return 0
        handled = 0
        for msg in messages:
            if msg.get_type() == "BAD_DATA":
                state.bad_frames += 1
                continue
            state.messages_received += 1
            try:
                self.handle(state, msg)
                handled += 1
            except (ValueError, TypeError, OverflowError, IndexError, KeyError):
                state.bad_frames += 1
        self.messages_handled += handled
        self._flush_status_texts()
        return handled

    def _for_us(self, msg) -> bool:
        """ArduPilot routing: a message aimed at another system is not processed here."""
        target = getattr(msg, "target_system", None)
        if target is None:
            return True
        component = getattr(msg, "target_component", 0)
        return target in (0, self.sysid) and component in (0, COMPONENT_ID)

    def handle(self, state: LinkState, msg) -> None:
        handler = self._handlers.get(msg.get_type())
        if handler is None or not self._for_us(msg):
            return
        handler(state, msg)

    # ----------------------------------------------------------- telemetry
    def tick(self) -> None:
        """Send whatever is due on every link (simulated time; wall time for heartbeats
        in lockstep), the pending parameter stream, STATUSTEXTs and mode-change beats."""
        now = self.vehicle.time
        wall = time.monotonic()
        telemetry = self._telemetry()
        if self.autopilot.mode_changed:
            self.autopilot.mode_changed = False
            self._broadcast(lambda s: self._heartbeat(s, telemetry))
        self._flush_status_texts()
        for link in list(self.links):
            state = self.links[link]
            self._send_params(state)
            for msg_id, builder in self._builders.items():
                if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT and self.heartbeat_on_wall_clock:
                    if wall - self._last_wall_heartbeat.get(link, -math.inf) >= 1.0:
                        self._last_wall_heartbeat[link] = wall
                        self._send(state, builder(state, telemetry))
                    continue
                interval = self._interval(state, msg_id)
                if interval is None:
                    continue
                due = state.next_due.get(msg_id)
                if due is None or due > now + interval:
                    due = now
                if now + 1e-9 >= due:
                    self._send_built(state, builder(state, telemetry))
                    due += interval
                    state.next_due[msg_id] = due if due > now else now + interval

    def _telemetry(self) -> VehicleTelemetry:
        """The vehicle's telemetry with the estimate the autopilot has (start-up applied)."""
        telemetry = self.vehicle.telemetry()
        estimate = self.autopilot.estimate(telemetry.nav)
        if estimate is telemetry.nav:
            return telemetry
        return dataclasses.replace(telemetry, nav=estimate)

    def _send_built(self, state: LinkState, built) -> None:
        if isinstance(built, list):
            for msg in built:
                self._send(state, msg)
        else:
            self._send(state, built)

    def _flush_status_texts(self) -> None:
        texts = self.autopilot.status_texts
        while texts:
            severity, text = texts.popleft()
            self._broadcast(
                lambda s, sev=severity, t=text: s.mav.statustext_encode(sev, t.encode())
            )

    # -------------------------------------------------------- message makers
    # Rounded, not truncated: the simulated time is a sum of 2 ms steps in floating point
    # (0.26 s reads 0.25999...), and int() would stamp it a millisecond early.
    def _time_boot_ms(self) -> int:
        return round(self.vehicle.time * 1000.0) & 0xFFFFFFFF

    def _time_usec(self) -> int:
        return round(self.vehicle.time * 1e6)

    def _heartbeat(self, state, tel):
        ap = self.autopilot
        return state.mav.heartbeat_encode(
            mavlink.MAV_TYPE_SUBMARINE,
            mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
            ap.base_mode,
            int(ap.mode),
            ap.system_status,
            3,
        )

    def _sys_status(self, state, tel):
        ap = self.autopilot
        health = (
            SENSORS
            if tel.nav.depth_healthy
            else SENSORS & ~(mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE)
        )
        if not ap.ahrs_aligned:
            health &= ~mavlink.MAV_SYS_STATUS_AHRS
        if not ap.battery_healthy:
            health &= ~mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        # As ArduPilot: the pre-arm bit is present and enabled, healthy when checks pass.
        prearm = mavlink.MAV_SYS_STATUS_PREARM_CHECK
        if ap.armed or not ap.prearm_failures() and ap.battery_healthy:
            health |= prearm
        return state.mav.sys_status_encode(
            SENSORS | prearm,
            SENSORS | prearm,
            health,
            150,
            int(tel.battery_voltage * 1000),
            int(tel.battery_current * 100),
            100,
            0,
            0,
            0,
            0,
            0,
            0,
        )

    def _power_status(self, state, tel):
        return state.mav.power_status_encode(5000, 0, mavlink.MAV_POWER_STATUS_BRICK_VALID)

    def _meminfo(self, state, tel):
        return state.mav.meminfo_encode(0, 65535, 131072)

    def _guided_target(self):
        ap = self.autopilot
        if ap.mode != Mode.GUIDED or ap.guided.kind == "angle":
            return None
        return ap.guided

    def _nav_controller_output(self, state, tel):
        target = self._guided_target()
        nav = tel.nav
        if target is None or target.position_ned is None or not nav.position_ok:
            return None
        delta = target.position_ned - nav.position_ned
        bearing = math.degrees(math.atan2(delta[1], delta[0]))
        return state.mav.nav_controller_output_encode(
            math.degrees(nav.rpy[0]),
            math.degrees(nav.rpy[1]),
            int(bearing),
            int(bearing),
            min(int(np.linalg.norm(delta[:2])), 65535),
            float(target.position_ned[2] - nav.position_ned[2]) * -1.0,
            0.0,
            0.0,
        )

    def _position_target_global(self, state, tel):
        target = self._guided_target()
        if target is None or target.position_ned is None:
            return None
        lat, lon, alt = frames.ned_to_geodetic(target.position_ned, *self.origin)
        v = target.velocity_ned
        return state.mav.position_target_global_int_encode(
            self._time_boot_ms(),
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            0,
            int(lat),
            int(lon),
            float(-target.position_ned[2]),
            float(v[0]),
            float(v[1]),
            float(v[2]),
            0.0,
            0.0,
            0.0,
            float(target.yaw or 0.0),
            float(target.yaw_rate),
        )

    def _named_value_floats(self, state, tel):
        js = self.autopilot.joystick
        values = {
            "CamTilt": 1.0 - ((js.cam_tilt - 1500) / 400.0 / 2.0 + 0.5),
            "CamPan": 1.0 - ((js.cam_pan - 1500) / 400.0 / 2.0 + 0.5),
            "TetherTrn": 0.0,
            "Lights1": (js.lights1 - 1100) / 800.0,
            "Lights2": (js.lights2 - 1100) / 800.0,
            "PilotGain": js.gain,
            "InputHold": 0.0,
            "RollPitch": 1.0 if js.roll_pitch_mode else 0.0,
        }
        t = self._time_boot_ms()
        return [
            state.mav.named_value_float_encode(t, name.encode(), float(values[name]))
            for name in NAMED_VALUE_NAMES
        ]

    def _imu_values(self, tel):
        acc = np.asarray(tel.accel_frd) / 9.80665 * 1000.0  # milli-g
        gyro = np.asarray(tel.nav.gyro) * 1000.0  # mrad/s
        acc = np.clip(np.nan_to_num(acc), -32768, 32767).astype(int)
        gyro = np.clip(np.nan_to_num(gyro), -32768, 32767).astype(int)
        return acc, gyro

    def _raw_imu(self, state, tel):
        acc, gyro = self._imu_values(tel)
        return state.mav.raw_imu_encode(self._time_usec(), *acc, *gyro, 0, 0, 0, 0, 3000)

    def _scaled_imu2(self, state, tel):
        acc, gyro = self._imu_values(tel)
        return state.mav.scaled_imu2_encode(self._time_boot_ms(), *acc, *gyro, 0, 0, 0, 3000)

    def _scaled_pressure(self, state, tel):
        return state.mav.scaled_pressure_encode(
            self._time_boot_ms(),
            tel.internal_pressure_pa / 100.0,
            0.0,
            int(tel.internal_temperature_c * 100),
            0,
        )

    def _scaled_pressure2(self, state, tel):
        return state.mav.scaled_pressure2_encode(
            self._time_boot_ms(),
            float(tel.water_pressure_pa) / 100.0,
            0.0,
            int(tel.water_temperature_c * 100),
            0,
        )

    def _servo_output_raw(self, state, tel):
        pwm = [int(v) for v in self.autopilot.pwm] + [0] * 8
        return state.mav.servo_output_raw_encode(self._time_usec() & 0xFFFFFFFF, 0, *pwm)

    def _rc_channels(self, state, tel):
        values = [int(v) & 0xFFFF for v in self.autopilot.rc.radio_in[:18]]
        return state.mav.rc_channels_encode(self._time_boot_ms(), 18, *values, 255)

    def _global_position_int(self, state, tel):
        nav = tel.nav
        altitude = float(nav.altitude)
        if nav.position_ok:
            lat, lon, _ = frames.ned_to_geodetic(nav.position_ned, *self.origin)
            velocity = np.asarray(nav.velocity_ned) * 100.0
        else:
            lat = lon = 0
            velocity = np.array([0.0, 0.0, -nav.climb_rate * 100.0])
        velocity = np.clip(np.nan_to_num(velocity), -32768, 32767).astype(int)
        heading = int(math.degrees(frames.wrap_angle(nav.rpy[2])) * 100.0) % 36000
        return state.mav.global_position_int_encode(
            self._time_boot_ms(),
            int(lat),
            int(lon),
            int((self.origin[2] + altitude) * 1000.0),
            int(altitude * 1000.0),
            *velocity,
            heading,
        )

    def _local_position_ned(self, state, tel):
        nav = tel.nav
        if not nav.position_ok:
            return None
        p, v = nav.position_ned, nav.velocity_ned
        return state.mav.local_position_ned_encode(
            self._time_boot_ms(),
            float(p[0]),
            float(p[1]),
            float(p[2]),
            float(v[0]),
            float(v[1]),
            float(v[2]),
        )

    def _attitude(self, state, tel):
        nav = tel.nav
        return state.mav.attitude_encode(
            self._time_boot_ms(), *(float(a) for a in nav.rpy), *(float(w) for w in nav.gyro)
        )

    def _attitude_quaternion(self, state, tel):
        nav = tel.nav
        q = frames.euler_to_quat_wxyz(nav.rpy)
        return state.mav.attitude_quaternion_encode(
            self._time_boot_ms(),
            *(float(c) for c in q),
            *(float(w) for w in nav.gyro),
            [0.0, 0.0, 0.0, 0.0],
        )

    def _ahrs2(self, state, tel):
        nav = tel.nav
        lat, lon = 0, 0
        if nav.position_ok:
            lat, lon, _ = frames.ned_to_geodetic(nav.position_ned, *self.origin)
        return state.mav.ahrs2_encode(
            *(float(a) for a in nav.rpy), float(nav.altitude), int(lat), int(lon)
        )

    def _vfr_hud(self, state, tel):
        nav = tel.nav
        speed = 0.0 if not nav.position_ok else float(np.linalg.norm(nav.velocity_ned[:2]))
        heading = int(math.degrees(frames.wrap_angle(nav.rpy[2]))) % 360
        throttle = int(self.autopilot.motor_inputs.throttle * 100)
        return state.mav.vfr_hud_encode(
            0.0,
            speed,
            heading,
            throttle,
            float(self.origin[2] + nav.altitude),
            float(nav.climb_rate),
        )

    def _ahrs(self, state, tel):
        return state.mav.ahrs_encode(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _system_time(self, state, tel):
        unix_usec = int((self.boot_wall + self.vehicle.time) * 1e6)
        return state.mav.system_time_encode(unix_usec, self._time_boot_ms())

    def _battery_status(self, state, tel):
        voltage_mv = int(tel.battery_voltage * 1000)
        cells = [min(voltage_mv, 65534)] + [65535] * 9
        return state.mav.battery_status_encode(
            0,
            mavlink.MAV_BATTERY_FUNCTION_ALL,
            mavlink.MAV_BATTERY_TYPE_LIPO,
            32767,
            cells,
            int(tel.battery_current * 100),
            -1,
            -1,
            100,
        )

    def _ekf_status_report(self, state, tel):
        if not self.autopilot.ahrs_aligned:
            # ArduPilot: UNINITIALIZED until the EKF starts, then no flag until the
            # tilt and yaw alignments are complete.
            flags = 0 if self.autopilot.ekf_started else mavlink.EKF_UNINITIALIZED
            return state.mav.ekf_status_report_encode(flags, 0.0, 0.0, 0.0, 0.0, 0.0)
        flags = mavlink.EKF_ATTITUDE | mavlink.EKF_VELOCITY_VERT | mavlink.EKF_POS_VERT_ABS
        if tel.nav.position_ok:
            flags |= (
                mavlink.EKF_VELOCITY_HORIZ
                | mavlink.EKF_POS_HORIZ_REL
                | mavlink.EKF_POS_HORIZ_ABS
                | mavlink.EKF_PRED_POS_HORIZ_REL
                | mavlink.EKF_PRED_POS_HORIZ_ABS
            )
        else:
            flags |= mavlink.EKF_CONST_POS_MODE
        return state.mav.ekf_status_report_encode(flags, 0.0, 0.0, 0.0, 0.0, 0.0)

    def _vibration(self, state, tel):
        return state.mav.vibration_encode(self._time_usec(), 0.0, 0.0, 0.0, 0, 0, 0)

    def _autopilot_version(self, state, tel):
        major, minor, patch = FIRMWARE_VERSION
        version = (major << 24) | (minor << 16) | (patch << 8) | FIRMWARE_TYPE_OFFICIAL
        custom = list(FIRMWARE_GIT_HASH.encode()[:8])
        return state.mav.autopilot_version_encode(
            CAPABILITIES,
            version,
            0,
            0,
            0,
            custom,
            [0] * 8,
            [0] * 8,
            0x1209,
            0x5741,
            0x4D414E5441,
            [0] * 18,
        )

    def _home_position(self, state, tel):
        home = self.autopilot.home_ned
        lat, lon, alt = frames.ned_to_geodetic(home, *self.origin)
        return state.mav.home_position_encode(
            int(lat),
            int(lon),
            int(alt * 1000),
            float(home[0]),
            float(home[1]),
            float(home[2]),
            [1.0, 0.0, 0.0, 0.0],
            0.0,
            0.0,
            0.0,
            self._time_usec(),
        )

    # -------------------------------------------------------------- inputs
    def _from_gcs(self, msg) -> bool:
        return msg.get_srcSystem() == int(self.params["SYSID_MYGCS"])

    def _on_heartbeat(self, state, msg):
        if self._from_gcs(msg):
            self.autopilot.gcs_heartbeat()

    def _on_manual_control(self, state, msg):
        if not self._from_gcs(msg) or msg.target != self.sysid:
            return
        self.autopilot.manual_control(
            msg.x,
            msg.y,
            msg.z,
            msg.r,
            msg.buttons,
            getattr(msg, "s", 0) or 0,
            getattr(msg, "t", 0) or 0,
            getattr(msg, "buttons2", 0) or 0,
        )
        self.pilot_frames += 1
        if self.on_pilot_frame is not None:
            self.on_pilot_frame()

    def _on_rc_override(self, state, msg):
        if not self._from_gcs(msg):
            return
        channels = [getattr(msg, f"chan{i}_raw", 0) for i in range(1, 19)]
        self.autopilot.rc_channels_override(channels)
        self.pilot_frames += 1
        if self.on_pilot_frame is not None:
            self.on_pilot_frame()

    def _ack(self, state, msg, command: int, result: int) -> None:
        self._send(
            state,
            state.mav.command_ack_encode(
                command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            ),
        )

    def _on_set_mode(self, state, msg):
        result = self._set_mode_common(msg.base_mode, msg.custom_mode)
        self._ack(state, msg, mavlink.MAVLINK_MSG_ID_SET_MODE, result)

    def _set_mode_common(self, base_mode: float, custom_mode: float) -> int:
        if not _finite(base_mode, custom_mode):
            return MAV_RESULT_FAILED
        if not int(base_mode) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return MAV_RESULT_UNSUPPORTED
        if not 0 <= custom_mode < 2**32:
            return MAV_RESULT_FAILED
        return (
            MAV_RESULT_ACCEPTED
            if self.autopilot.set_mode(int(custom_mode))
            else (MAV_RESULT_FAILED)
        )

    def _on_command_long(self, state, msg):
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        result = self._command(state, msg, msg.command, p)
        if result is not None:
            self._ack(state, msg, msg.command, result)

    def _on_command_int(self, state, msg):
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.x, msg.y, msg.z)
        command = msg.command
        if command == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            result = (
                MAV_RESULT_ACCEPTED
                if self.autopilot.set_mode(Mode.POSHOLD)
                else (MAV_RESULT_FAILED)
            )
        elif command == mavlink.MAV_CMD_NAV_LAND:
            result = (
                MAV_RESULT_ACCEPTED
                if self.autopilot.set_mode(Mode.SURFACE)
                else (MAV_RESULT_FAILED)
            )
        else:
            result = self._command(state, msg, command, p)
        if result is not None:
            self._ack(state, msg, command, result)

    def _command(self, state, msg, command: int, p) -> int | None:
        ap = self.autopilot
        if command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            if not _finite(p[0], p[1]):
                return MAV_RESULT_FAILED
            if p[0] == 1.0:
                if ap.armed:
                    return MAV_RESULT_ACCEPTED
                return (
                    MAV_RESULT_ACCEPTED
                    if ap.arm(force=p[1] == FORCE_ARM_MAGIC)
                    else (MAV_RESULT_FAILED)
                )
            if p[0] == 0.0:
                return (
                    MAV_RESULT_ACCEPTED
                    if ap.disarm(force=p[1] == FORCE_DISARM_MAGIC)
                    else (MAV_RESULT_FAILED)
                )
            return MAV_RESULT_UNSUPPORTED
        if command == mavlink.MAV_CMD_DO_SET_MODE:
            return self._set_mode_common(p[0], p[1])
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return self._set_message_interval(state, p[0], p[1])
        if command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            return self._get_message_interval(state, p[0])
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            return self._request_message(state, p[0])
        if command == mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            if p[0] != 1.0:
                return MAV_RESULT_FAILED
            self._send(state, self._autopilot_version(state, None))
            return MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_RUN_PREARM_CHECKS:
            failures = ap.prearm_failures()
            for failure in failures:
                ap.send_text(2, f"PreArm: {failure}")
            return MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_DO_FLIGHTTERMINATION:
            if _finite(p[0]) and p[0] > 0.5:
                ap.disarm(force=True)
                return MAV_RESULT_ACCEPTED
            return MAV_RESULT_FAILED
        if command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
            if ap.armed:
                return MAV_RESULT_FAILED
            if p[0] == 1.0:
                self._ack(state, msg, command, MAV_RESULT_ACCEPTED)
                self.vehicle.reboot()
                self.autopilot.restart_startup()  # a reboot boots: estimate invalid again
                return None
            return MAV_RESULT_UNSUPPORTED
        if command == mavlink.MAV_CMD_PREFLIGHT_CALIBRATION:
            return MAV_RESULT_FAILED if ap.armed else MAV_RESULT_ACCEPTED
        if command == mavlink.MAV_CMD_DO_SET_HOME:
            nav = ap.nav
            if p[0] == 1.0 or (p[4] == 0 and p[5] == 0):
                if nav is None or not nav.position_ok:
                    return MAV_RESULT_FAILED
                ap.home_ned = np.array(nav.position_ned, dtype=float)
                return MAV_RESULT_ACCEPTED
            return MAV_RESULT_FAILED
        return MAV_RESULT_UNSUPPORTED

    def _set_message_interval(self, state, msg_id: float, interval_us: float) -> int:
        if not _finite(msg_id, interval_us) or int(msg_id) not in self._builders:
            return MAV_RESULT_FAILED
        msg_id = int(msg_id)
        if interval_us == 0:
            if self._default_interval(state, msg_id) is None and msg_id not in state.overrides:
                return MAV_RESULT_FAILED
            state.overrides.pop(msg_id, None)
        elif interval_us < 0:
            state.overrides[msg_id] = -1.0
        else:
            state.overrides[msg_id] = min(max(interval_us, 1000.0), 60e6) / 1e6
        state.next_due.pop(msg_id, None)
        return MAV_RESULT_ACCEPTED

    def _get_message_interval(self, state, msg_id: float) -> int:
        if not _finite(msg_id) or int(msg_id) not in self._builders:
            return MAV_RESULT_FAILED
        interval = self._interval(state, int(msg_id))
        value = -1 if interval is None else int(interval * 1e6)
        self._send(state, state.mav.message_interval_encode(int(msg_id), value))
        return MAV_RESULT_ACCEPTED

    def _request_message(self, state, msg_id: float) -> int:
        if not _finite(msg_id) or int(msg_id) not in self._builders:
            return MAV_RESULT_FAILED
        built = self._builders[int(msg_id)](state, self._telemetry())
        if built is None:
            return MAV_RESULT_FAILED
        self._send_built(state, built)
        return MAV_RESULT_ACCEPTED

    def _on_autopilot_version_request(self, state, msg):
        self._send(state, self._autopilot_version(state, None))

    def _on_request_data_stream(self, state, msg):
        if msg.req_stream_id == mavlink.MAV_DATA_STREAM_ALL:
            streams = list(STREAMS)
        elif msg.req_stream_id in STREAMS:
            streams = [msg.req_stream_id]
        else:
            return
        rate = float(msg.req_message_rate) if msg.start_stop else 0.0
        for stream in streams:
            state.stream_rates[stream] = rate
            suffix = STREAMS[stream][0]
            self.params.set_from_mavlink(f"SR{state.group}_{suffix}", rate)
            for msg_id in STREAMS[stream][1]:
                state.next_due.pop(msg_id, None)

    def _param_value(self, state, name: str, index: int):
        spec = self.params.spec(name)
        return state.mav.param_value_encode(
            name.encode(), float(self.params[name]), spec.param_type, len(self.params), index
        )

    def _on_param_request_list(self, state, msg):
        major, minor, patch = FIRMWARE_VERSION
        for text in (
            f"ArduSub V{major}.{minor}.{patch} ({FIRMWARE_GIT_HASH})",
            "MANTA simulator (MuJoCo) board",
            "Frame: VECTORED_6DOF",
        ):
            self._send(state, state.mav.statustext_encode(6, text.encode()))
        state.param_queue = list(range(len(self.params)))

    def _send_params(self, state: LinkState) -> None:
        if not state.param_queue:
            return
        batch, state.param_queue = (
            state.param_queue[:PARAMS_PER_TICK],
            state.param_queue[PARAMS_PER_TICK:],
        )
        for index in batch:
            self._send(state, self._param_value(state, self.params.name_at(index), index))

    @staticmethod
    def _param_name(raw) -> str:
        if isinstance(raw, bytes):
            raw = raw.decode("ascii", errors="replace")
        return str(raw).split("\x00")[0]

    def _on_param_request_read(self, state, msg):
        if msg.param_index >= 0:
            name = self.params.name_at(msg.param_index)
            index = msg.param_index
        else:
            name = self._param_name(msg.param_id)
            index = self.params.index_of(name) if name in self.params else None
        if name is None or index is None:
            return
        self._send(state, self._param_value(state, name, index))

    def _on_param_set(self, state, msg):
        name = self._param_name(msg.param_id)
        if self.params.set_from_mavlink(name, float(msg.param_value)) is None:
            return
        self.autopilot.params_changed()
        self._broadcast(lambda s: self._param_value(s, name, 65535))

    def _on_position_target_local(self, state, msg):
        ap = self.autopilot
        nav = ap.nav
        if ap.mode != Mode.GUIDED or msg.coordinate_frame not in LOCAL_FRAMES or nav is None:
            return
        if not nav.position_ok:
            return
        mask = msg.type_mask
        pos_ignore = bool(mask & 0b111)
        vel_ignore = bool(mask & 0b111000)
        acc_ignore = bool(mask & 0b111000000)
        yaw_ignore = bool(mask & 0x400)
        yaw_rate_ignore = bool(mask & 0x800)
        if not acc_ignore or (pos_ignore and vel_ignore):
            return
        frame = msg.coordinate_frame
        body = frame in (
            mavlink.MAV_FRAME_BODY_NED,
            mavlink.MAV_FRAME_BODY_OFFSET_NED,
            mavlink.MAV_FRAME_BODY_FRD,
        )
        offset = frame != mavlink.MAV_FRAME_LOCAL_NED
        yaw_now = float(nav.rpy[2])

        def rotate(v):
            if not body:
                return v
            c, s = math.cos(yaw_now), math.sin(yaw_now)
            return np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])

        position = None
        if not pos_ignore:
            position = rotate(np.array([msg.x, msg.y, msg.z], dtype=float))
            if offset:
                position = position + np.array([*nav.position_ned[:2], -nav.altitude])
        velocity = None if vel_ignore else rotate(np.array([msg.vx, msg.vy, msg.vz], float))
        yaw = None
        if not yaw_ignore:
            yaw = float(msg.yaw) + (yaw_now if frame == mavlink.MAV_FRAME_BODY_OFFSET_NED else 0.0)
        yaw_rate = None if yaw_rate_ignore else float(msg.yaw_rate)
        ap.set_guided_target(position, velocity, yaw, yaw_rate)

    def _on_position_target_global(self, state, msg):
        ap = self.autopilot
        mask = msg.type_mask
        pos_ignore = bool(mask & 0b111)
        vel_ignore = bool(mask & 0b111000)
        acc_ignore = bool(mask & 0b111000000)
        if not acc_ignore or msg.coordinate_frame not in RELATIVE_ALT_FRAMES:
            return
        if ap.mode == Mode.ALT_HOLD:
            if not mask & 0b100:
                ap.set_depth_target(float(msg.alt))
            return
        if ap.mode != Mode.GUIDED or (pos_ignore and vel_ignore):
            return
        position = None
        if not pos_ignore:
            if not (-90e7 <= msg.lat_int <= 90e7 and -180e7 <= msg.lon_int <= 180e7):
                return
            position = frames.geodetic_to_ned(
                msg.lat_int, msg.lon_int, float(msg.alt) + self.origin[2], *self.origin
            )
        velocity = None if vel_ignore else np.array([msg.vx, msg.vy, msg.vz], dtype=float)
        yaw = None if mask & 0x400 else float(msg.yaw)
        yaw_rate = None if mask & 0x800 else float(msg.yaw_rate)
        ap.set_guided_target(position, velocity, yaw, yaw_rate)

    def _on_attitude_target(self, state, msg):
        mask = msg.type_mask
        if mask & 0x80:  # attitude ignored: ArduSub uses nothing else of this message
            return
        q = np.array(msg.q, dtype=float)
        norm = float(np.linalg.norm(q)) if np.all(np.isfinite(q)) else 0.0
        if norm < 0.5:
            return
        rpy = frames.quat_wxyz_to_euler(q / norm)
        if mask & 0x40:
            self.autopilot.set_attitude_target(rpy, None)
        else:
            self.autopilot.set_attitude_target(rpy, float(msg.thrust))

    def _on_mission_request_list(self, state, msg):
        self._send(
            state,
            state.mav.mission_count_encode(
                msg.get_srcSystem(), msg.get_srcComponent(), 0, getattr(msg, "mission_type", 0)
            ),
        )

    def _on_ftp(self, state, msg):
        payload = bytes(msg.payload)
        if len(payload) < 12:
            return
        seq = int.from_bytes(payload[0:2], "little")
        reply = bytearray(251)
        reply[0:2] = ((seq + 1) & 0xFFFF).to_bytes(2, "little")
        reply[2] = payload[2]  # session
        reply[3] = 129  # NAK
        reply[4] = 1  # size of data
        reply[5] = payload[3]  # the refused opcode
        reply[12] = 10  # FileNotFound: no MAVFTP parameter file here, use PARAM_REQUEST_LIST
        self._send(
            state,
            state.mav.file_transfer_protocol_encode(
                0, msg.get_srcSystem(), msg.get_srcComponent(), list(reply)
            ),
        )

    def _on_timesync(self, state, msg):
        if msg.tc1 == 0:
            self._send(state, state.mav.timesync_encode(int(time.monotonic_ns()), msg.ts1))

    def _on_setup_signing(self, state, msg):
        refusal = self.signing.setup(msg.secret_key, msg.initial_timestamp, self.autopilot.armed)
        if refusal is not None:
            self.autopilot.send_text(mavlink.MAV_SEVERITY_WARNING, refusal)
            return
        for link_state in self.links.values():  # every link, at once (load_signing_key)
            self.signing.attach(link_state.mav, link_state.link)

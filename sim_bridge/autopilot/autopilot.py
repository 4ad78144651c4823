"""The ArduSub emulation: modes, arming, pilot input, failsafes, the mixer.

One :class:`Autopilot` is one vehicle's firmware. It knows nothing of sockets:
the MAVLink endpoint decodes messages into the calls below, and the simulator
calls :meth:`Autopilot.update` once per control period with a
:class:`NavigationEstimate`, getting back the 8 motor PWMs. Everything inside
speaks ArduSub's frames (NED world, FRD body) and units at its interfaces
(metres, radians, seconds); the plant's world z-up / FLU data is converted
before it arrives (``manta.model.frames``).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field, replace
from enum import IntEnum

import numpy as np

from sim_bridge.autopilot import params as P
from sim_bridge.autopilot.controllers import (
    AttitudeController,
    DepthController,
    PositionController,
)
from sim_bridge.autopilot.mixing import MixerSettings, MotorInputs, motor_pwm
from sim_bridge.autopilot.params import ParameterStore
from sim_bridge.autopilot.pilot import (
    CH_FORWARD,
    CH_LATERAL,
    CH_PITCH,
    CH_ROLL,
    CH_THROTTLE,
    CH_YAW,
    JoystickState,
    RcInput,
    manual_control_to_overrides,
)


class Mode(IntEnum):
    """ArduSub's Mode::Number."""

    STABILIZE = 0
    ACRO = 1
    ALT_HOLD = 2
    AUTO = 3
    GUIDED = 4
    CIRCLE = 7
    SURFACE = 9
    POSHOLD = 16
    MANUAL = 19
    MOTOR_DETECT = 20
    SURFTRAK = 21


EMULATED_MODES = (
    Mode.MANUAL,
    Mode.STABILIZE,
    Mode.ALT_HOLD,
    Mode.POSHOLD,
    Mode.GUIDED,
    Mode.SURFACE,
)
MODES_REQUIRING_POSITION = (Mode.GUIDED, Mode.POSHOLD, Mode.AUTO, Mode.CIRCLE)
MODES_REQUIRING_DEPTH = (Mode.ALT_HOLD, Mode.POSHOLD, Mode.GUIDED, Mode.SURFACE, Mode.AUTO)
GUIDED_BASE_MODES = (Mode.AUTO, Mode.GUIDED, Mode.CIRCLE, Mode.POSHOLD)

# STATUSTEXT severities (MAV_SEVERITY).
SEVERITY_CRITICAL = 2
SEVERITY_WARNING = 4
SEVERITY_INFO = 6

FS_PILOT_INPUT_DISARM = 2
FS_GCS_DISABLED, FS_GCS_WARN, FS_GCS_DISARM, FS_GCS_HOLD, FS_GCS_SURFACE = 0, 1, 2, 3, 4

GUIDED_POSVEL_TIMEOUT = 3.0
GUIDED_ATTITUDE_TIMEOUT = 1.0
ATTITUDE_TARGET_NO_GPS_TIMEOUT = 5.0
YAW_SETTLE_TIME = 0.25


@dataclass(frozen=True)
class NavigationEstimate:
    """What the autopilot's EKF knows, in ArduSub's frames.

    rpy: ZYX Euler of NED<-FRD (rad); gyro: FRD body rates (rad/s);
    altitude: m up from the pressure reference (negative underwater);
    climb_rate: m/s up; position_ned / velocity_ned: m, m/s from the
    positioning system, or None without a fix.
    """

    rpy: np.ndarray
    gyro: np.ndarray
    altitude: float
    climb_rate: float
    position_ned: np.ndarray | None = None
    velocity_ned: np.ndarray | None = None
    depth_healthy: bool = True

    @property
    def position_ok(self) -> bool:
        return self.position_ned is not None and self.velocity_ned is not None

    @property
    def finite(self) -> bool:
        isfinite = math.isfinite
        if not (isfinite(self.altitude) and isfinite(self.climb_rate)):
            return False
        values = np.ravel(self.rpy).tolist() + np.ravel(self.gyro).tolist()
        if self.position_ok:
            values += np.ravel(self.position_ned).tolist() + np.ravel(self.velocity_ned).tolist()
        # math.isfinite per element: np.isfinite's call costs more on 3-vectors
        return all(map(isfinite, values))


@dataclass
class GuidedTarget:
    """The active GUIDED sub-mode target (ArduSub's GuidedMode)."""

    kind: str = "position"  # position | velocity | posvel | angle
    position_ned: np.ndarray | None = None
    velocity_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    yaw: float | None = None
    yaw_rate: float = 0.0
    attitude_rpy: np.ndarray | None = None
    climb_rate: float = 0.0
    updated: float = 0.0


@dataclass
class Failsafes:
    pilot_input: bool = False
    gcs: bool = False
    last_gcs_warn: float = -math.inf

    @property
    def any_active(self) -> bool:
        return self.pilot_input or self.gcs


class Autopilot:
    """ArduSub (VECTORED_6DOF frame), one control step at a time."""

    def __init__(self, params: ParameterStore | None = None, control_rate_hz: float = 50.0):
        if not 1.0 <= control_rate_hz <= 1000.0:
            raise ValueError(f"control_rate_hz must be in [1, 1000], got {control_rate_hz}")
        self.params = params if params is not None else ParameterStore()
        self.dt = 1.0 / control_rate_hz
        self._mixer: tuple[int, MixerSettings] | None = None
        self.status_texts: deque[tuple[int, str]] = deque(maxlen=64)
        # The start-up a real autopilot goes through (SIM_AHRS_ALIGN, SIM_POS_DELAY,
        # SIM_BATT_DELAY after boot): on where the vehicle is served over MAVLink (the
        # endpoint turns it on), off in-process, where benchmarks arm at time 0.
        self.emulate_startup = False
        # Once through it, a reset (the simulator's teleport, between learning trials)
        # keeps the estimate: only a power-on or a MAVLink reboot (restart_startup) again.
        self.startup_complete = False
        self._startup_reported = 0
        self._nav: NavigationEstimate | None = None
        self.reset()

    # ----------------------------------------------------------------- state
    def reset(self) -> None:
        """Boot state: disarmed, MANUAL, no pilot or GCS seen."""
        self.now = 0.0
        self.mode = Mode.MANUAL
        self.mode_changed = False
        self.armed = False
        self.rc = RcInput(override_time=self.params["RC_OVERRIDE_TIME"])
        self.joystick = JoystickState(gain=P.joystick_gain_at_boot(self.params))
        self.failsafe = Failsafes()
        self.last_pilot_input = 0.0
        self.last_gcs_seen = -math.inf
        self.gcs_seen = False
        self.nav = None
        self.home_ned = np.zeros(3)
        self.motor_inputs = MotorInputs()
        self.pwm = np.full(8, 1500, dtype=np.int64)
        self.attitude = AttitudeController(self.params)
        self.depth = DepthController(self.params)
        self.position = PositionController(self.params)
        self.guided = GuidedTarget()
        self.attitude_target_no_gps: tuple[np.ndarray, float] | None = None
        self.altitude_target = 0.0
        self.climbing = False
        self.yaw_hold: float | None = None
        self.last_pilot_yaw_input = -math.inf
        self.position_hold_ne: np.ndarray | None = None
        self.at_surface = False
        self._params_version = self.params.version

    # --------------------------------------------------------------- start-up
    @property
    def nav(self) -> NavigationEstimate | None:
        """The EKF's estimate: what the sensors give, as far as start-up lets it know it."""
        return self._nav

    @nav.setter
    def nav(self, value: NavigationEstimate | None) -> None:
        self._nav = self.estimate(value)

    def _booted_for(self, seconds: float) -> bool:
        return not self.emulate_startup or self.startup_complete or self.now >= seconds

    def restart_startup(self) -> None:
        """Go through the start-up again (a reboot asked over MAVLink)."""
        self.startup_complete = False
        self._startup_reported = 0

    @property
    def ahrs_aligned(self) -> bool:
        """The EKF has its attitude and heading (ATTITUDE.yaw reads 0 until then)."""
        return self._booted_for(self.params["SIM_AHRS_ALIGN"])

    @property
    def ekf_started(self) -> bool:
        """The EKF runs (EKF_STATUS_REPORT stops saying UNINITIALIZED), half-way to alignment."""
        return self._booted_for(0.5 * self.params["SIM_AHRS_ALIGN"])

    @property
    def position_source_up(self) -> bool:
        """The positioning system feeds the EKF (after the alignment, whatever its delay)."""
        return self.ahrs_aligned and self._booted_for(self.params["SIM_POS_DELAY"])

    @property
    def battery_healthy(self) -> bool:
        return self._booted_for(self.params["SIM_BATT_DELAY"])

    def estimate(self, nav: NavigationEstimate | None) -> NavigationEstimate | None:
        """``nav`` (the sensors' truth) as the EKF reports it at :attr:`now`.

        Before the heading alignment the yaw is exactly 0 and there is no horizontal
        position; then the heading jumps to the true one; the position appears once
        the position source is up. After start-up (or without its emulation) ``nav``.
        """
        if nav is None or self.position_source_up:
            return nav
        if self.ahrs_aligned:
            if nav.position_ned is None:
                return nav
            return replace(nav, position_ned=None, velocity_ned=None)
        rpy = np.array([nav.rpy[0], nav.rpy[1], 0.0])
        return replace(nav, rpy=rpy, position_ned=None, velocity_ned=None)

    def _report_startup(self) -> None:
        """The STATUSTEXTs ArduPilot's EKF3 sends as it starts (one per stage reached)."""
        stages = (
            (self.ekf_started, "EKF3 IMU0 initialised"),
            (self.ahrs_aligned, "EKF3 IMU0 tilt alignment complete"),
            (self.ahrs_aligned, "EKF3 IMU0 MAG0 initial yaw alignment complete"),
            (self.position_source_up, "EKF3 IMU0 origin set"),
        )
        while self._startup_reported < len(stages) and stages[self._startup_reported][0]:
            self.send_text(SEVERITY_INFO, stages[self._startup_reported][1])
            self._startup_reported += 1
        if self._startup_reported == len(stages) and self.battery_healthy:
            self.startup_complete = True

    @property
    def system_status(self) -> int:
        """MAV_STATE as GCS_MAVLINK_Sub::vehicle_system_status() reports it."""
        if self.failsafe.any_active:
            return 5  # CRITICAL
        return 4 if self.armed else 3  # ACTIVE / STANDBY

    @property
    def base_mode(self) -> int:
        flags = 16 | 64 | 1  # STABILIZE_ENABLED | MANUAL_INPUT_ENABLED | CUSTOM_MODE_ENABLED
        if self.mode in GUIDED_BASE_MODES:
            flags |= 8
        if self.armed:
            flags |= 128
        return flags

    def send_text(self, severity: int, text: str) -> None:
        self.status_texts.append((severity, text[:50]))

    def params_changed(self) -> None:
        """Re-read the parameters the loops and inputs cache.

        :meth:`update` calls it whenever the store's version moved, so a
        PARAM_SET and a Python ``params.set`` both apply at the next step.
        """
        self.rc.override_time = self.params["RC_OVERRIDE_TIME"]
        self.attitude.load_gains()
        self.depth.load_gains()
        self.position.load_gains()
        self._params_version = self.params.version

    def mixer_settings(self) -> MixerSettings:
        """The MOT_* parameters as the mixer reads them, rebuilt when a parameter changes."""
        p = self.params
        cached = self._mixer
        if cached is not None and cached[0] == p.version:
            return cached[1]
        settings = MixerSettings(
            pwm_min=int(p["MOT_PWM_MIN"]),
            pwm_max=int(p["MOT_PWM_MAX"]),
            directions=tuple(float(p[f"MOT_{i}_DIRECTION"] or 1.0) for i in range(1, 9)),
        )
        self._mixer = (p.version, settings)
        return settings

    # ---------------------------------------------------------------- arming
    def prearm_failures(self) -> list[str]:
        if self.params["ARMING_CHECK"] == 0:
            return []
        failures = []
        functions = {self.params[f"BTN{i}_FUNCTION"] for i in range(16)}
        functions |= {self.params[f"BTN{i}_SFUNCTION"] for i in range(16)}
        if not functions & {P.BUTTON_DISARM, P.BUTTON_ARM_TOGGLE}:
            failures.append("Must assign a disarm or arm_toggle button")
        if not self.ekf_started:
            failures.append("AHRS: EKF3 not started")
        elif not self.ahrs_aligned:
            failures.append("AHRS: EKF3 waiting for yaw alignment")
        elif self.nav is None or not self.nav.finite:
            failures.append("AHRS not healthy")
        elif not self.nav.depth_healthy:
            failures.append("Depth sensor not healthy")
        return failures

    def arm(self, force: bool = False) -> bool:
        """AP_Arming_Sub::arm(); ``force`` skips the pre-arm checks (magic 2989)."""
        if self.armed:
            return True
        if not force:
            failures = self.prearm_failures()
            if failures:
                for failure in failures:
                    self.send_text(SEVERITY_CRITICAL, f"PreArm: {failure}")
                return False
            if self.params["ARMING_CHECK"] != 0 and not self.battery_healthy:
                # An arm-time check (AP_Arming::arm_checks), hence "Arm:", not "PreArm:".
                self.send_text(SEVERITY_CRITICAL, "Arm: Battery 1 unhealthy")
                return False
        self.armed = True
        if self.nav is not None and self.nav.position_ok:
            self.home_ned = np.array(self.nav.position_ned, dtype=float)
        elif self.nav is not None:
            self.send_text(SEVERITY_WARNING, "Compass performance degraded")
        self._init_mode(self.mode)
        self.send_text(SEVERITY_INFO, "Arming motors")
        return True

    def disarm(self, force: bool = False) -> bool:
        """AP_Arming_Sub::disarm(); always succeeds from MAVLink."""
        if not self.armed:
            return True
        self.armed = False
        self.send_text(SEVERITY_INFO, "Disarming motors")
        return True

    # ----------------------------------------------------------------- modes
    def set_mode(self, mode: int) -> bool:
        """Sub::set_mode(): True if the vehicle is (now) in ``mode``."""
        if mode == self.mode:
            return True
        try:
            new_mode = Mode(int(mode))
        except ValueError:
            self.send_text(SEVERITY_WARNING, f"No such mode {int(mode)}")
            return False
        name = new_mode.name
        if new_mode not in EMULATED_MODES:
            self.send_text(SEVERITY_WARNING, f"Flight mode change failed {name}")
            return False
        nav = self.nav
        if new_mode in MODES_REQUIRING_POSITION and (nav is None or not nav.position_ok):
            self.send_text(SEVERITY_WARNING, f"Mode change failed: {name} requires position")
            return False
        if new_mode in MODES_REQUIRING_DEPTH and (nav is None or not nav.depth_healthy):
            self.send_text(SEVERITY_WARNING, f"Mode change failed: {name} need alt estimate")
            return False
        self.mode = new_mode
        self.mode_changed = True
        self._init_mode(new_mode)
        return True

    def _init_mode(self, mode: Mode) -> None:
        self.attitude.reset()
        self.depth.reset()
        self.position.reset()
        nav = self.nav
        self.yaw_hold = None if nav is None else float(nav.rpy[2])
        self.altitude_target = 0.0 if nav is None else float(nav.altitude)
        self.climbing = False
        self.position_hold_ne = None
        if nav is not None and nav.position_ok:
            self.position_hold_ne = np.array(nav.position_ned[:2], dtype=float)
        if mode == Mode.GUIDED:
            self.guided = GuidedTarget(
                kind="position",
                position_ned=None
                if nav is None or not nav.position_ok
                else np.array([*nav.position_ned[:2], -nav.altitude]),
                yaw=self.yaw_hold,
                updated=self.now,
            )

    # ----------------------------------------------------------- pilot input
    def manual_control(
        self,
        x: int,
        y: int,
        z: int,
        r: int,
        buttons: int = 0,
        s: int = 0,
        t: int = 0,
        buttons2: int = 0,
    ) -> None:
        """MANUAL_CONTROL already filtered (sysid == SYSID_MYGCS, target == us)."""
        self.last_pilot_input = self.now
        self._gcs_contact()
        all_buttons = (int(buttons) & 0xFFFF) | ((int(buttons2) & 0xFFFF) << 16)
        self._handle_buttons(all_buttons)
        channels = manual_control_to_overrides(
            self.joystick,
            int(x),
            int(y),
            int(z),
            int(r),
            int(s),
            int(t),
            self.params["JS_THR_GAIN"],
        )
        for index, value in enumerate(channels):
            self.rc.set_override(index, value, self.now)
        self.rc.update(self.now)

    def rc_channels_override(self, channels: list[int]) -> None:
        """RC_CHANNELS_OVERRIDE already filtered (sysid == SYSID_MYGCS)."""
        self.last_pilot_input = self.now
        self._gcs_contact()
        self.rc.apply_rc_channels_override(channels, self.now)
        self.rc.update(self.now)

    def gcs_heartbeat(self) -> None:
        """A HEARTBEAT from sysid == SYSID_MYGCS."""
        self._gcs_contact()

    def _gcs_contact(self) -> None:
        self.gcs_seen = True
        self.last_gcs_seen = self.now

    def _button_function(self, index: int, shift: bool) -> int:
        if index >= 16:
            return P.BUTTON_NONE
        key = "SFUNCTION" if shift else "FUNCTION"
        return int(self.params[f"BTN{index}_{key}"])

    def _handle_buttons(self, all_buttons: int) -> None:
        previous = self.joystick.buttons_prev
        if not all_buttons & ~previous:
            # no button went down: nothing is pressed, whatever shift is
            self.joystick.buttons_prev = all_buttons
            return
        shift = any(
            all_buttons & (1 << i) and self._button_function(i, False) == P.BUTTON_SHIFT
            for i in range(16)
        )
        for i in range(32):
            pressed = bool(all_buttons & (1 << i))
            if pressed and not previous & (1 << i):
                self._button_press(self._button_function(i, shift))
        self.joystick.buttons_prev = all_buttons

    def _button_press(self, function: int) -> None:
        p = self.params
        js = self.joystick
        if function == P.BUTTON_ARM_TOGGLE:
            self.disarm() if self.armed else self.arm()
        elif function == P.BUTTON_ARM:
            self.arm()
        elif function == P.BUTTON_DISARM:
            self.disarm()
        elif function == P.BUTTON_MODE_MANUAL:
            self.set_mode(Mode.MANUAL)
        elif function == P.BUTTON_MODE_STABILIZE:
            self.set_mode(Mode.STABILIZE)
        elif function == P.BUTTON_MODE_DEPTH_HOLD:
            self.set_mode(Mode.ALT_HOLD)
        elif function == P.BUTTON_MODE_POSHOLD:
            self.set_mode(Mode.POSHOLD)
        elif function == P.BUTTON_MODE_GUIDED:
            self.set_mode(Mode.GUIDED)
        elif function in (P.BUTTON_GAIN_INC, P.BUTTON_GAIN_DEC):
            js.gain = P.joystick_gain_step(p, js.gain, 1 if function == P.BUTTON_GAIN_INC else -1)
            self.send_text(SEVERITY_INFO, f"#Gain: {round(js.gain * 100):2d}%")
        elif function == P.BUTTON_ROLL_PITCH_TOGGLE:
            js.roll_pitch_mode = not js.roll_pitch_mode
        elif function == P.BUTTON_LIGHTS1_BRIGHTER:
            js.lights1 = min(js.lights1 + int(p["JS_LIGHTS_STEP"]), 1900)
        elif function == P.BUTTON_LIGHTS1_DIMMER:
            js.lights1 = max(js.lights1 - int(p["JS_LIGHTS_STEP"]), 1100)
        elif function == P.BUTTON_MOUNT_CENTER:
            js.cam_tilt = js.cam_pan = 1500

    # --------------------------------------------------------------- guided
    def set_guided_target(
        self,
        position_ned: np.ndarray | None,
        velocity_ned: np.ndarray | None,
        yaw: float | None,
        yaw_rate: float | None,
    ) -> bool:
        """guided_set_destination / _velocity / _posvel; False if not in GUIDED."""
        if self.mode != Mode.GUIDED:
            return False
        values = [v for v in (position_ned, velocity_ned) if v is not None]
        values += [v for v in (yaw, yaw_rate) if v is not None]
        if not all(np.all(np.isfinite(v)) for v in values) or not values:
            return False
        if position_ned is not None and velocity_ned is not None:
            kind = "posvel"
        elif velocity_ned is not None:
            kind = "velocity"
        else:
            kind = "position"
        nav = self.nav
        self.guided = GuidedTarget(
            kind=kind,
            position_ned=None if position_ned is None else np.array(position_ned, dtype=float),
            velocity_ned=np.zeros(3) if velocity_ned is None else np.array(velocity_ned, float),
            yaw=yaw
            if yaw is not None
            else (
                self.guided.yaw
                if self.guided.yaw is not None
                else (None if nav is None else float(nav.rpy[2]))
            ),
            yaw_rate=0.0 if yaw_rate is None else float(yaw_rate),
            updated=self.now,
        )
        if yaw is not None:
            self.guided.yaw_rate = 0.0 if yaw_rate is None else float(yaw_rate)
        return True

    def set_depth_target(self, altitude: float) -> bool:
        """SET_POSITION_TARGET_GLOBAL_INT in ALT_HOLD: only z (altitude, m up) is used."""
        if self.mode != Mode.ALT_HOLD or not math.isfinite(altitude):
            return False
        self.altitude_target = float(min(altitude, self.params["SURFACE_DEPTH"] / 100.0))
        self.climbing = False
        return True

    def set_attitude_target(self, rpy: np.ndarray, thrust: float | None) -> bool:
        """SET_ATTITUDE_TARGET: ``thrust`` None = throttle ignored (no-GPS angle target)."""
        rpy = np.asarray(rpy, dtype=float)
        if not np.all(np.isfinite(rpy)) or (thrust is not None and not math.isfinite(thrust)):
            return False
        if thrust is None:
            self.attitude_target_no_gps = (rpy.copy(), self.now)
            return True
        if self.mode != Mode.GUIDED:
            return False
        thrust = min(max(float(thrust), 0.0), 1.0)
        if thrust >= 0.5:
            climb = (thrust - 0.5) * 2.0 * self.params["WPNAV_SPEED_UP"] / 100.0
        else:
            climb = (thrust - 0.5) * 2.0 * self.params["WPNAV_SPEED_DN"] / 100.0
        self.guided = GuidedTarget(
            kind="angle", attitude_rpy=rpy.copy(), climb_rate=climb, updated=self.now
        )
        self.altitude_target = float(self.nav.altitude) if self.nav is not None else 0.0
        return True

    # ------------------------------------------------------------- failsafes
    def _failsafe_pilot_input_check(self) -> None:
        p = self.params
        if p["FS_PILOT_INPUT"] == 0:
            self.failsafe.pilot_input = False
            return
        if self.now < self.last_pilot_input + p["FS_PILOT_TIMEOUT"]:
            self.failsafe.pilot_input = False
            return
        if self.failsafe.pilot_input:
            return
        self.failsafe.pilot_input = True
        self.send_text(SEVERITY_CRITICAL, "Lost manual control")
        self.rc.set_neutral_controls(self.now)
        self.joystick.pitch_trim = self.joystick.roll_trim = 0.0
        if p["FS_PILOT_INPUT"] == FS_PILOT_INPUT_DISARM:
            self.disarm()

    def _failsafe_gcs_check(self) -> None:
        p = self.params
        if not self.gcs_seen or p["FS_GCS_ENABLE"] == FS_GCS_DISABLED:
            return
        if self.now - self.last_gcs_seen < p["FS_GCS_TIMEOUT"]:
            self.failsafe.gcs = False
            return
        if not self.failsafe.gcs or self.now > self.failsafe.last_gcs_warn + 30.0:
            self.failsafe.last_gcs_warn = self.now
            gcs_id = int(p["SYSID_MYGCS"])
            self.send_text(SEVERITY_WARNING, f"MYGCS: {gcs_id}, heartbeat lost")
        if self.failsafe.gcs or not self.armed:
            self.failsafe.gcs = True
            return
        self.failsafe.gcs = True
        action = int(p["FS_GCS_ENABLE"])
        if action == FS_GCS_DISARM:
            self.disarm()
        elif action == FS_GCS_HOLD:
            if not self.set_mode(Mode.ALT_HOLD):
                self.disarm()
        elif action == FS_GCS_SURFACE:
            if not self.set_mode(Mode.SURFACE):
                self.disarm()

    # ------------------------------------------------------------ main loop
    def update(self, now: float, nav: NavigationEstimate) -> np.ndarray:
        """One control step at time ``now`` (s): failsafes, the mode, the mixer.

        Returns the 8 motor PWMs (us).
        """
        self.now = float(now)
        self.nav = nav
        nav = self.nav  # the estimate, not the truth: the autopilot flies what it knows
        if self.emulate_startup and not self.startup_complete:
            self._report_startup()
        if self.params.version != self._params_version:
            self.params_changed()
        self.rc.update(self.now)
        self._failsafe_pilot_input_check()
        self._failsafe_gcs_check()
        surface_limit = self.params["SURFACE_DEPTH"] / 100.0
        self.at_surface = nav.depth_healthy and nav.altitude > surface_limit - 0.05
        max_throttle = 1.0
        if not self.armed or not nav.finite:
            self.motor_inputs = MotorInputs()
            self._init_mode(self.mode)
        else:
            inputs, max_throttle = self._run_mode(nav)
            self.motor_inputs = inputs
        self.pwm = motor_pwm(self.motor_inputs, self.mixer_settings(), self.armed, max_throttle)
        return self.pwm

    def _pilot_lean_and_yaw_rate(self) -> tuple[float, float, float]:
        angle_max = math.radians(self.params["ANGLE_MAX"] / 100.0)
        roll = self.rc.norm_input_dz(CH_ROLL, 30) * angle_max
        pitch = self.rc.norm_input_dz(CH_PITCH, 30) * angle_max
        # control_in +-4500 centidegrees x ACRO_YAW_P -> centidegrees/s.
        yaw_rate = math.radians(
            self.rc.norm_input_dz(CH_YAW, 40) * 45.0 * self.params["ACRO_YAW_P"]
        )
        return roll, pitch, yaw_rate

    def _stabilize_attitude(
        self, nav: NavigationEstimate, roll_t: float, pitch_t: float, yaw_rate_t: float
    ):
        no_gps = self.attitude_target_no_gps
        if no_gps is not None and self.now - no_gps[1] <= ATTITUDE_TARGET_NO_GPS_TIMEOUT:
            rpy_t = no_gps[0]
            self.yaw_hold = float(rpy_t[2])
            return self.attitude.update(
                nav.rpy, nav.gyro, rpy_t[0], rpy_t[1], rpy_t[2], 0.0, self.dt
            )
        if yaw_rate_t != 0.0:
            self.last_pilot_yaw_input = self.now
            self.yaw_hold = float(nav.rpy[2])
            return self.attitude.update(
                nav.rpy, nav.gyro, roll_t, pitch_t, None, yaw_rate_t, self.dt
            )
        if self.now < self.last_pilot_yaw_input + YAW_SETTLE_TIME or self.yaw_hold is None:
            self.yaw_hold = float(nav.rpy[2])
            return self.attitude.update(nav.rpy, nav.gyro, roll_t, pitch_t, None, 0.0, self.dt)
        return self.attitude.update(nav.rpy, nav.gyro, roll_t, pitch_t, self.yaw_hold, 0.0, self.dt)

    def _pilot_climb_rate(self) -> float:
        """Sub::get_pilot_desired_climb_rate() in m/s (deadband THR_DZ about 500)."""
        p = self.params
        control = self.rc.control_in_throttle()
        top = 500.0 + p["THR_DZ"]
        bottom = 500.0 - p["THR_DZ"]
        speed_up = p["PILOT_SPEED_UP"]
        speed_dn = p["PILOT_SPEED_DN"] or speed_up
        if control < bottom:
            rate = speed_dn * (control - bottom) / bottom
        elif control > top:
            rate = speed_up * (control - top) / (1000.0 - top)
        else:
            rate = 0.0
        return min(max(rate, -speed_dn), speed_up) / 100.0

    def _depth_throttle(self, nav: NavigationEstimate, climb_rate: float, speeds) -> float:
        surface = self.params["SURFACE_DEPTH"] / 100.0
        if climb_rate != 0.0:
            self.climbing = True
            self.altitude_target = float(
                np.clip(
                    self.altitude_target + climb_rate * self.dt,
                    nav.altitude - 0.5,
                    nav.altitude + 0.5,
                )
            )
        elif self.climbing:
            self.climbing = False
            self.altitude_target = float(nav.altitude)
        if self.at_surface:
            self.altitude_target = min(self.altitude_target, surface)
        return self.depth.update(
            nav.altitude,
            nav.climb_rate,
            self.altitude_target,
            climb_rate,
            speeds[0],
            speeds[1],
            self.dt,
        )

    def _surface_max_throttle(self, nav: NavigationEstimate) -> float:
        smt = self.params["SURFACE_MAX_THR"]
        distance = (self.params["SURFACE_DEPTH"] - nav.altitude * 100.0) * 0.01
        return smt + (1.0 - smt) * min(max(distance, 0.0), 1.0)

    def _run_mode(self, nav: NavigationEstimate) -> tuple[MotorInputs, float]:
        rc = self.rc
        p = self.params
        throttle_stick = (rc.norm_input(CH_THROTTLE) + 1.0) / 2.0
        forward = rc.norm_input(CH_FORWARD)
        lateral = rc.norm_input(CH_LATERAL)
        if self.mode == Mode.MANUAL:
            return MotorInputs(
                roll=rc.norm_input(CH_ROLL),
                pitch=rc.norm_input(CH_PITCH),
                yaw=rc.norm_input(CH_YAW),
                throttle=throttle_stick,
                forward=forward,
                lateral=lateral,
            ), 1.0
        roll_t, pitch_t, yaw_rate_t = self._pilot_lean_and_yaw_rate()
        pilot_speeds = (
            p["PILOT_SPEED_UP"] / 100.0,
            (p["PILOT_SPEED_DN"] or p["PILOT_SPEED_UP"]) / 100.0,
        )
        if self.mode == Mode.STABILIZE:
            att = self._stabilize_attitude(nav, roll_t, pitch_t, yaw_rate_t)
            return MotorInputs(att.roll, att.pitch, att.yaw, throttle_stick, forward, lateral), 1.0
        if self.mode == Mode.ALT_HOLD:
            att = self._stabilize_attitude(nav, roll_t, pitch_t, yaw_rate_t)
            throttle = self._depth_throttle(nav, self._pilot_climb_rate(), pilot_speeds)
            return MotorInputs(att.roll, att.pitch, att.yaw, throttle, forward, lateral), (
                self._surface_max_throttle(nav)
            )
        if self.mode == Mode.SURFACE:
            if self.at_surface:
                self.set_mode(Mode.ALT_HOLD)
            att = self._stabilize_attitude(nav, roll_t, pitch_t, yaw_rate_t)
            climb = p["WPNAV_SPEED_UP"] / 100.0
            self.altitude_target = float(nav.altitude)
            throttle = self.depth.update(
                nav.altitude, nav.climb_rate, nav.altitude, climb, climb, pilot_speeds[1], self.dt
            )
            return MotorInputs(att.roll, att.pitch, att.yaw, throttle, forward, lateral), 1.0
        if self.mode == Mode.POSHOLD:
            return self._run_poshold(
                nav, roll_t, pitch_t, yaw_rate_t, forward, lateral, pilot_speeds
            )
        if self.mode == Mode.GUIDED:
            return self._run_guided(nav)
        return MotorInputs(), 1.0

    def _run_poshold(self, nav, roll_t, pitch_t, yaw_rate_t, forward, lateral, speeds):
        att = self._stabilize_attitude(nav, roll_t, pitch_t, yaw_rate_t)
        throttle = self._depth_throttle(nav, self._pilot_climb_rate(), speeds)
        if not nav.position_ok:
            return MotorInputs(att.roll, att.pitch, att.yaw, throttle, forward, lateral), 1.0
        deadzone = 30.0 / 400.0
        if abs(forward) > deadzone or abs(lateral) > deadzone:
            self.position_hold_ne = np.array(nav.position_ned[:2], dtype=float)
            self.position.reset()
            return MotorInputs(att.roll, att.pitch, att.yaw, throttle, forward, lateral), 1.0
        if self.position_hold_ne is None:
            self.position_hold_ne = np.array(nav.position_ned[:2], dtype=float)
        fwd, lat = self.position.update(
            nav.position_ned[:2],
            nav.velocity_ned[:2],
            float(nav.rpy[2]),
            self.position_hold_ne,
            np.zeros(2),
            self.params["WPNAV_SPEED"] / 100.0,
            self.dt,
        )
        return MotorInputs(att.roll, att.pitch, att.yaw, throttle, fwd, lat), (
            self._surface_max_throttle(nav)
        )

    def _run_guided(self, nav: NavigationEstimate) -> tuple[MotorInputs, float]:
        p = self.params
        g = self.guided
        speeds = (p["WPNAV_SPEED_UP"] / 100.0, p["WPNAV_SPEED_DN"] / 100.0)
        if g.kind == "angle":
            if self.now - g.updated > GUIDED_ATTITUDE_TIMEOUT:
                rpy_t, climb = np.array([0.0, 0.0, float(nav.rpy[2])]), 0.0
                if g.attitude_rpy is not None:
                    rpy_t[2] = g.attitude_rpy[2]
            else:
                rpy_t, climb = g.attitude_rpy, g.climb_rate
            att = self.attitude.update(
                nav.rpy, nav.gyro, rpy_t[0], rpy_t[1], rpy_t[2], 0.0, self.dt
            )
            self.altitude_target += climb * self.dt
            throttle = self.depth.update(
                nav.altitude,
                nav.climb_rate,
                self.altitude_target,
                climb,
                speeds[0],
                speeds[1],
                self.dt,
            )
            return MotorInputs(att.roll, att.pitch, att.yaw, throttle, 0.0, 0.0), 1.0
        if g.kind in ("velocity", "posvel") and self.now - g.updated > GUIDED_POSVEL_TIMEOUT:
            # The target times out: stop, i.e. hold where the vehicle is now.
            g.kind = "position"
            g.position_ned = np.array([*nav.position_ned[:2], -nav.altitude])
            g.velocity_ned = np.zeros(3)
            g.yaw_rate = 0.0
            g.yaw = float(nav.rpy[2])
        if g.yaw_rate != 0.0 and g.yaw is not None:
            g.yaw = float(g.yaw + g.yaw_rate * self.dt)
        yaw_target = g.yaw if g.yaw is not None else float(nav.rpy[2])
        att = self.attitude.update(nav.rpy, nav.gyro, 0.0, 0.0, yaw_target, 0.0, self.dt)
        position_ne = None if g.position_ned is None else g.position_ned[:2]
        velocity_ff = g.velocity_ned[:2] if g.kind in ("velocity", "posvel") else np.zeros(2)
        fwd, lat = self.position.update(
            nav.position_ned[:2],
            nav.velocity_ned[:2],
            float(nav.rpy[2]),
            position_ne,
            velocity_ff,
            p["WPNAV_SPEED"] / 100.0,
            self.dt,
        )
        if g.position_ned is not None:
            self.altitude_target = float(-g.position_ned[2])
            climb_ff = -float(g.velocity_ned[2]) if g.kind == "posvel" else 0.0
        else:
            climb_ff = -float(g.velocity_ned[2])
            self.altitude_target = float(
                np.clip(
                    self.altitude_target + climb_ff * self.dt,
                    nav.altitude - 0.5,
                    nav.altitude + 0.5,
                )
            )
        throttle = self.depth.update(
            nav.altitude,
            nav.climb_rate,
            self.altitude_target,
            climb_ff,
            speeds[0],
            speeds[1],
            self.dt,
        )
        return MotorInputs(att.roll, att.pitch, att.yaw, throttle, fwd, lat), (
            self._surface_max_throttle(nav)
        )

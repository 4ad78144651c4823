"""ArduSub's parameter table, as the PARAM protocol exposes it.

Defaults are ArduSub's (``ArduSub/Parameters.cpp``, ``GCS_MAVLink_Parameters.cpp``,
``AP_Motors6DOF``), with the BlueROV2 Heavy frame file applied
(``FRAME_CONFIG`` 2 and its MOT_* values), because the simulated vehicle is a
Heavy. Controller gains (``ATC_*``, ``PSC_*``) keep ArduPilot's names; their
values are tuned for this simulator's plant (see the controllers module).

Semantics at the wire follow ArduSub 4.5's ``GCS_MAVLINK::handle_param_set``
(``GCS_Param.cpp``) and ``AP_Param::set_float`` (:meth:`ParameterStore.set_from_mavlink`):

- values travel as float32: a value beyond the float32 range arrives as +-inf;
- an unknown name is ignored (no reply), a NaN or infinite value is ignored;
- a REAL32 parameter stores the float32 value; an integer one adds 0.01 away
  from zero, truncates, and is constrained to its type's range (INT8 -128..127,
  ...), so 2.7 -> 2 and 1e9 -> 127 for an INT8;
- a parameter's @Range is **not** enforced on set: it is metadata for ground
  stations, and ArduSub stores an out-of-range value as given. The firmware
  constrains the value where it uses it; for the joystick gains we emulate that
  use (``ArduSub/joystick.cpp``: :func:`joystick_gain_at_boot`,
  :func:`joystick_gain_step`), so an out-of-range JS_GAIN_* never scales a stick
  beyond what ArduSub allows (0.1..1.0).

The Python API (:meth:`ParameterStore.set`) is stricter: an unknown name or a
value outside the declared range raises ValueError naming both.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import ardupilotmega as mavlink

INT8 = mavlink.MAV_PARAM_TYPE_INT8
INT16 = mavlink.MAV_PARAM_TYPE_INT16
INT32 = mavlink.MAV_PARAM_TYPE_INT32
REAL32 = mavlink.MAV_PARAM_TYPE_REAL32

_TYPE_RANGE = {INT8: (-128, 127), INT16: (-32768, 32767), INT32: (-(2**31), 2**31 - 1)}


@dataclass(frozen=True)
class ParameterSpec:
    """One parameter: its name (<= 16 chars), default, MAVLink type and allowed range."""

    name: str
    default: float
    param_type: int
    minimum: float
    maximum: float


# Joystick button functions (AP_JSButton.h JSButton::button_function_t).
BUTTON_NONE = 0
BUTTON_SHIFT = 1
BUTTON_ARM_TOGGLE = 2
BUTTON_ARM = 3
BUTTON_DISARM = 4
BUTTON_MODE_MANUAL = 5
BUTTON_MODE_STABILIZE = 6
BUTTON_MODE_DEPTH_HOLD = 7
BUTTON_MODE_POSHOLD = 8
BUTTON_MODE_GUIDED = 11
BUTTON_MOUNT_CENTER = 21
BUTTON_MOUNT_TILT_UP = 22
BUTTON_MOUNT_TILT_DOWN = 23
BUTTON_MOUNT_PAN_RIGHT = 26
BUTTON_MOUNT_PAN_LEFT = 27
BUTTON_LIGHTS1_BRIGHTER = 32
BUTTON_LIGHTS1_DIMMER = 33
BUTTON_GAIN_TOGGLE = 41
BUTTON_GAIN_INC = 42
BUTTON_GAIN_DEC = 43
BUTTON_TRIM_ROLL_INC = 44
BUTTON_TRIM_ROLL_DEC = 45
BUTTON_TRIM_PITCH_INC = 46
BUTTON_TRIM_PITCH_DEC = 47
BUTTON_INPUT_HOLD_SET = 48
BUTTON_ROLL_PITCH_TOGGLE = 49

# ArduSub default_js_buttons(): (function, shift function) per 0-based button.
DEFAULT_BUTTONS = (
    (BUTTON_NONE, BUTTON_NONE),
    (BUTTON_MODE_MANUAL, BUTTON_NONE),
    (BUTTON_MODE_DEPTH_HOLD, BUTTON_NONE),
    (BUTTON_MODE_STABILIZE, BUTTON_NONE),
    (BUTTON_DISARM, BUTTON_NONE),
    (BUTTON_SHIFT, BUTTON_NONE),
    (BUTTON_ARM, BUTTON_NONE),
    (BUTTON_MOUNT_CENTER, BUTTON_NONE),
    (BUTTON_INPUT_HOLD_SET, BUTTON_NONE),
    (BUTTON_MOUNT_TILT_DOWN, BUTTON_MOUNT_PAN_LEFT),
    (BUTTON_MOUNT_TILT_UP, BUTTON_MOUNT_PAN_RIGHT),
    (BUTTON_GAIN_INC, BUTTON_TRIM_PITCH_DEC),
    (BUTTON_GAIN_DEC, BUTTON_TRIM_PITCH_INC),
    (BUTTON_LIGHTS1_DIMMER, BUTTON_TRIM_ROLL_DEC),
    (BUTTON_LIGHTS1_BRIGHTER, BUTTON_TRIM_ROLL_INC),
    (BUTTON_NONE, BUTTON_NONE),
)

STREAM_PARAM_SUFFIXES = (
    ("RAW_SENS", 2),
    ("EXT_STAT", 2),
    ("RC_CHAN", 2),
    ("RAW_CTRL", 0),
    ("POSITION", 3),
    ("EXTRA1", 10),
    ("EXTRA2", 10),
    ("EXTRA3", 3),
    ("PARAMS", 0),
    ("ADSB", 0),
)

# Number of serial ports with SRn_ stream-rate groups (SERIAL0..SERIAL3).
STREAM_RATE_GROUPS = 4


def _specs() -> list[ParameterSpec]:
    s: list[ParameterSpec] = []

    def add(name, default, param_type=REAL32, minimum=-1e9, maximum=1e9):
        s.append(ParameterSpec(name, float(default), param_type, float(minimum), float(maximum)))

    add("SYSID_THISMAV", 1, INT16, 1, 255)
    add("SYSID_MYGCS", 255, INT16, 1, 255)
    add("FORMAT_VERSION", 1, INT16, 0, 32767)
    add("FRAME_CONFIG", 2, INT8, 0, 7)
    add("ARMING_CHECK", 1, INT32, 0, 2**31 - 1)
    add("ANGLE_MAX", 4500, INT16, 1000, 8000)
    add("ACRO_YAW_P", 4.5, REAL32, 1, 10)
    add("SURFACE_DEPTH", -10, INT16, -100, 0)
    add("SURFACE_MAX_THR", 0.1, REAL32, 0, 1)
    add("PILOT_SPEED_UP", 100, INT16, 20, 500)
    add("PILOT_SPEED_DN", 0, INT16, 0, 500)
    add("PILOT_SPEED", 200, INT16, 10, 1000)
    add("PILOT_ACCEL_Z", 100, INT16, 50, 500)
    add("THR_DZ", 100, INT16, 0, 300)
    add("WPNAV_SPEED", 100, REAL32, 20, 2000)
    add("WPNAV_SPEED_UP", 100, REAL32, 10, 1000)
    add("WPNAV_SPEED_DN", 50, REAL32, 10, 500)
    add("WPNAV_ACCEL", 100, REAL32, 50, 500)
    add("BARO_SPEC_GRAV", 1.0, REAL32, 0.98, 1.05)
    add("MOT_PWM_MIN", 1100, INT16, 800, 1500)
    add("MOT_PWM_MAX", 1900, INT16, 1500, 2200)
    add("MOT_FV_CPLNG_K", 1.0, REAL32, 0, 1.5)
    add("MOT_BAT_CURR_MAX", 0, REAL32, 0, 200)
    add("MOT_SPIN_MIN", 0.15, REAL32, 0, 0.3)
    add("MOT_SPIN_MAX", 0.95, REAL32, 0.9, 1)
    add("MOT_THST_EXPO", 0.65, REAL32, -1, 1)
    add("MOT_THST_HOVER", 0.35, REAL32, 0.2, 0.8)
    for i in range(1, 9):
        add(f"MOT_{i}_DIRECTION", 1, INT8, -1, 1)
    for i in range(1, 9):
        add(f"SERVO{i}_FUNCTION", 32 + i, INT16, -1, 200)
        add(f"SERVO{i}_MIN", 1100, INT16, 800, 2200)
        add(f"SERVO{i}_MAX", 1900, INT16, 800, 2200)
        add(f"SERVO{i}_TRIM", 1500, INT16, 800, 2200)
    add("RC_OVERRIDE_TIME", 3.0, REAL32, -1, 120)
    add("RC_PROTOCOLS", 0, INT32, 0, 2**31 - 1)
    add("FLTMODE_CH", 0, INT8, 0, 16)
    for key, channel in (("PITCH", 1), ("ROLL", 2), ("THROTTLE", 3), ("YAW", 4)):
        add(f"RCMAP_{key}", channel, INT8, 1, 16)
    add("RCMAP_FORWARD", 5, INT8, 1, 16)
    add("RCMAP_LATERAL", 6, INT8, 1, 16)
    for i in range(1, 12):
        add(f"RC{i}_MIN", 1100, INT16, 800, 2200)
        add(f"RC{i}_MAX", 1900, INT16, 800, 2200)
        add(f"RC{i}_TRIM", 1500, INT16, 800, 2200)
        add(f"RC{i}_DZ", 40 if i == 4 else 30, INT16, 0, 200)
    add("RC7_OPTION", 214, INT16, 0, 500)
    add("RC8_OPTION", 213, INT16, 0, 500)
    add("FS_GCS_ENABLE", 2, INT8, 0, 4)
    add("FS_GCS_TIMEOUT", 5.0, REAL32, 0.1, 120)
    add("FS_PILOT_INPUT", 2, INT8, 0, 2)
    add("FS_PILOT_TIMEOUT", 3.0, REAL32, 0.1, 3.0)
    add("FS_LEAK_ENABLE", 1, INT8, 0, 2)
    add("FS_EKF_ACTION", 0, INT8, 0, 2)
    add("FS_EKF_THRESH", 0.8, REAL32, 0.6, 1.0)
    add("FS_CRASH_CHECK", 0, INT8, 0, 2)
    add("FS_PRESS_ENABLE", 0, INT8, 0, 1)
    add("FS_PRESS_MAX", 105000, INT32, 0, 2**31 - 1)
    add("FS_TEMP_ENABLE", 0, INT8, 0, 1)
    add("FS_TEMP_MAX", 62, INT8, 0, 100)
    add("FS_TERRAIN_ENAB", 0, INT8, 0, 2)
    add("BATT_MONITOR", 4, INT8, 0, 30)
    add("BATT_CAPACITY", 18000, INT32, 0, 2**31 - 1)
    add("BATT_FS_LOW_ACT", 0, INT8, 0, 2)
    add("BATT_LOW_VOLT", 0, REAL32, 0, 100)
    add("JS_GAIN_DEFAULT", 0.5, REAL32, 0.1, 1.0)
    add("JS_GAIN_MAX", 1.0, REAL32, 0.2, 1.0)
    add("JS_GAIN_MIN", 0.25, REAL32, 0.1, 0.8)
    add("JS_GAIN_STEPS", 4, INT8, 1, 10)
    add("JS_THR_GAIN", 1.0, REAL32, 0.5, 4.0)
    add("JS_CAM_TILT_STEP", 50, REAL32, 30, 400)
    add("JS_LIGHTS_STEP", 100, REAL32, 30, 200)
    for i, (function, shift_function) in enumerate(DEFAULT_BUTTONS):
        add(f"BTN{i}_FUNCTION", function, INT8, 0, 255)
        add(f"BTN{i}_SFUNCTION", shift_function, INT8, 0, 255)
    # Attitude loops: angle P (rad/s per rad) -> rate PID (normalised output per rad/s).
    # Roll/pitch I 0.6: with the centre of buoyancy 0.04 m above the CoM the righting
    # moment is 4x that of 0.01 m, and I 0.1 left a tilt held ~15 % short for seconds
    # and a tail of degrees after release; 0.6 settles both in ~3 s, without overshoot.
    for axis, rate_p, rate_i, rate_d in (
        ("RLL", 0.35, 0.6, 0.0),
        ("PIT", 0.35, 0.6, 0.0),
        ("YAW", 0.45, 0.05, 0.0),
    ):
        add(f"ATC_ANG_{axis}_P", 3.0, REAL32, 0, 20)
        add(f"ATC_RAT_{axis}_P", rate_p, REAL32, 0, 5)
        add(f"ATC_RAT_{axis}_I", rate_i, REAL32, 0, 5)
        add(f"ATC_RAT_{axis}_D", rate_d, REAL32, 0, 1)
        add(f"ATC_RAT_{axis}_IMAX", 0.3, REAL32, 0, 1)
    # Depth: position P (1/s) -> velocity PID (normalised throttle per m/s).
    add("PSC_POSZ_P", 1.0, REAL32, 0, 10)
    add("PSC_VELZ_P", 3.0, REAL32, 0, 10)
    add("PSC_VELZ_I", 0.4, REAL32, 0, 10)
    add("PSC_VELZ_IMAX", 0.5, REAL32, 0, 1)
    # Horizontal position: position P (1/s) -> velocity PID (normalised per m/s).
    add("PSC_POSXY_P", 0.5, REAL32, 0, 10)
    add("PSC_VELXY_P", 3.0, REAL32, 0, 10)
    add("PSC_VELXY_I", 0.1, REAL32, 0, 10)
    add("PSC_VELXY_IMAX", 0.4, REAL32, 0, 1)
    for group in range(STREAM_RATE_GROUPS):
        for suffix, rate in STREAM_PARAM_SUFFIXES:
            add(f"SR{group}_{suffix}", rate, INT16, 0, 50)
    for i in range(4):
        add(f"SERIAL{i}_PROTOCOL", 2 if i < 2 else -1, INT8, -1, 50)
    add("LOG_BITMASK", 830, INT32, 0, 2**31 - 1)
    add("INS_GYRO_FILTER", 20, INT16, 0, 256)
    add("COMPASS_USE", 1, INT8, 0, 1)
    add("EK3_ENABLE", 1, INT8, 0, 1)
    add("AHRS_EKF_TYPE", 3, INT8, 0, 11)
    add("GPS_TYPE", 0, INT8, 0, 50)
    add("LIGHTS_STEPS", 8, INT8, 1, 10)
    add("SIM_SPEEDUP", 1, REAL32, 0.1, 1000)
    # SITL-only: the start-up the served simulator emulates (s of simulated time after
    # boot; 0 = at once). The EKF reports no attitude, and ATTITUDE.yaw reads exactly 0,
    # until the heading alignment at SIM_AHRS_ALIGN; no horizontal position
    # (LOCAL_POSITION_NED absent) until the position source is up at SIM_POS_DELAY; the
    # battery monitor reads unhealthy (arming refused) until SIM_BATT_DELAY.
    add("SIM_AHRS_ALIGN", 1.5, REAL32, 0, 600)
    add("SIM_POS_DELAY", 2.5, REAL32, 0, 600)
    add("SIM_BATT_DELAY", 1.0, REAL32, 0, 600)
    for spec in s:
        if len(spec.name) > 16:
            raise AssertionError(f"parameter name {spec.name!r} is longer than 16 characters")
    return s


PARAMETER_SPECS: tuple[ParameterSpec, ...] = tuple(_specs())


class ParameterStore:
    """The vehicle's parameters, in a fixed order (the PARAM_VALUE index)."""

    def __init__(self, overrides: dict[str, float] | None = None):
        self._specs = {spec.name: spec for spec in PARAMETER_SPECS}
        self._names = [spec.name for spec in PARAMETER_SPECS]
        self._index = {name: i for i, name in enumerate(self._names)}
        self._values = {spec.name: spec.default for spec in PARAMETER_SPECS}
        # Counts stores: whoever caches values derived from parameters compares it.
        self.version = 0
        for name, value in (overrides or {}).items():
            self.set(name, value)

    def __len__(self) -> int:
        return len(self._names)

    def __contains__(self, name: str) -> bool:
        return name in self._specs

    def __getitem__(self, name: str) -> float:
        return self._values[name]

    @property
    def names(self) -> list[str]:
        return list(self._names)

    def spec(self, name: str) -> ParameterSpec:
        return self._specs[name]

    def index_of(self, name: str) -> int:
        return self._index[name]

    def name_at(self, index: int) -> str | None:
        return self._names[index] if 0 <= index < len(self._names) else None

    def get(self, name: str, default: float | None = None) -> float | None:
        return self._values.get(name, default)

    def set(self, name: str, value: float) -> float:
        """Set from Python: unknown names and out-of-range values raise ValueError."""
        if name not in self._specs:
            raise ValueError(f"unknown parameter {name!r}; known ones include {self._names[:8]}")
        spec = self._specs[name]
        value = float(value)
        if not math.isfinite(value) or not spec.minimum <= value <= spec.maximum:
            raise ValueError(
                f"parameter {name} must be in [{spec.minimum:g}, {spec.maximum:g}], got {value}"
            )
        return self._store(spec, value)

    def set_from_mavlink(self, name: str, value: float) -> float | None:
        """Set as ArduSub's PARAM_SET does; returns the stored value, None if ignored.

        Unknown name, NaN, or a value that is infinite as float32 (|v| > 3.4e38,
        what the wire would carry) -> ignored. Otherwise stored with
        ``AP_Param::set_float``'s conversion (see the module docstring), even
        outside the parameter's @Range, as ArduSub does.
        """
        spec = self._specs.get(name)
        if spec is None:
            return None
        value = float32(value)
        if not math.isfinite(value):
            return None
        if spec.param_type in _TYPE_RANGE:
            low, high = _TYPE_RANGE[spec.param_type]
            biased = float32(value + (0.01 if value >= 0 else -0.01))
            value = float(min(max(math.trunc(biased), low), high))
        self._values[spec.name] = value
        self.version += 1
        return value

    def _store(self, spec: ParameterSpec, value: float) -> float:
        if spec.param_type in _TYPE_RANGE:
            low, high = _TYPE_RANGE[spec.param_type]
            value = float(min(max(round(value), low), high))
        self._values[spec.name] = value
        self.version += 1
        return value


def float32(value: float) -> float:
    """``value`` as the nearest float32 (the wire's type); beyond its range -> +-inf."""
    value = float(value)
    try:
        return struct.unpack("<f", struct.pack("<f", value))[0]
    except OverflowError:
        return math.copysign(math.inf, value)


def _constrain(value: float, low: float, high: float) -> float:
    """ArduPilot's constrain_float: NaN -> the midpoint, else clamped."""
    if math.isnan(value):
        return (low + high) / 2.0
    return min(max(value, low), high)


def joystick_gain_at_boot(params: ParameterStore) -> float:
    """The pilot gain ``Sub::init_joystick()`` starts with (``ArduSub/joystick.cpp``).

    JS_GAIN_STEPS < 1 is saved as 1. JS_GAIN_DEFAULT is used (constrained to
    [JS_GAIN_MIN, JS_GAIN_MAX]) when it lies within them (+-0.01) or there is
    one step; otherwise the step nearest the middle,
    ``min + (steps // 2 - 1) * (max - min) / (steps - 1)``. The result is
    always constrained to [0.1, 1.0].
    """
    if params["JS_GAIN_STEPS"] < 1:
        params.set_from_mavlink("JS_GAIN_STEPS", 1)
    steps = int(params["JS_GAIN_STEPS"])
    default, low, high = params["JS_GAIN_DEFAULT"], params["JS_GAIN_MIN"], params["JS_GAIN_MAX"]
    if steps == 1 or (high + 0.01 > default > low - 0.01):
        gain = _constrain(default, low, high)
    else:
        gain = low + (steps // 2 - 1) * (high - low) / (steps - 1)
    return _constrain(gain, 0.1, 1.0)


def joystick_gain_step(params: ParameterStore, gain: float, direction: int) -> float:
    """The gain after a gain-increase (+1) or -decrease (-1) button (``joystick.cpp``).

    As ArduSub, first saves JS_GAIN_MIN constrained to [0.1, 0.8], JS_GAIN_MAX
    to [JS_GAIN_MIN, 1.0] and JS_GAIN_STEPS to [1, 10]; then one step of
    (max - min) / (steps - 1) within [min, max] (one step: the default gain).
    """
    params.set_from_mavlink("JS_GAIN_MIN", _constrain(params["JS_GAIN_MIN"], 0.10, 0.80))
    low = params["JS_GAIN_MIN"]
    params.set_from_mavlink("JS_GAIN_MAX", _constrain(params["JS_GAIN_MAX"], low, 1.0))
    params.set_from_mavlink("JS_GAIN_STEPS", _constrain(params["JS_GAIN_STEPS"], 1, 10))
    high, steps = params["JS_GAIN_MAX"], int(params["JS_GAIN_STEPS"])
    if steps == 1:
        return _constrain(params["JS_GAIN_DEFAULT"], low, high)
    return _constrain(gain + (1 if direction > 0 else -1) * (high - low) / (steps - 1), low, high)

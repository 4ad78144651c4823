"""PARAM_SET as ArduSub 4.5 takes it (GCS_Param.cpp, AP_Param::set_float, joystick.cpp)."""

from __future__ import annotations

import math
import os
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from sim_bridge.autopilot import Autopilot  # noqa: E402
from sim_bridge.autopilot import params as P  # noqa: E402
from sim_bridge.autopilot.params import ParameterStore, float32  # noqa: E402
from sim_bridge.simulator import Simulator, SimulatorServer  # noqa: E402
from sim_bridge.transport import TcpServer  # noqa: E402

GAIN_INC_BUTTON = 11  # ArduSub's default_js_buttons(): button 11 = gain increase


def test_values_the_wire_cannot_carry_are_ignored_and_the_old_value_kept():
    params = ParameterStore()
    for value in (-1e40, 1e39, math.inf, -math.inf, math.nan):
        assert params.set_from_mavlink("JS_GAIN_DEFAULT", value) is None, value
        assert params.set_from_mavlink("FS_GCS_ENABLE", value) is None, value
    assert params["JS_GAIN_DEFAULT"] == 0.5 and params["FS_GCS_ENABLE"] == 2
    assert params.version == 0
    # The largest float32 is still a float.
    assert params.set_from_mavlink("SURFACE_MAX_THR", 3.4e38) == float32(3.4e38)


def test_integers_are_converted_as_ap_param_set_float_does():
    params = ParameterStore()
    # +-0.01 then truncation toward zero (not rounding), then the type's range.
    assert params.set_from_mavlink("FS_GCS_ENABLE", 2.7) == 2.0  # INT8
    assert params.set_from_mavlink("FS_GCS_ENABLE", 2.995) == 3.0
    assert params.set_from_mavlink("MOT_1_DIRECTION", -0.995) == -1.0
    assert params.set_from_mavlink("BTN0_FUNCTION", 1e9) == 127.0  # INT8 max
    assert params.set_from_mavlink("SURFACE_DEPTH", -1e6) == -32768.0  # INT16 min
    assert params.set_from_mavlink("ARMING_CHECK", 1e30) == 2**31 - 1  # INT32 max
    # REAL32 holds the float32 the wire carried.
    assert params.set_from_mavlink("JS_THR_GAIN", 0.1) == float32(0.1) != 0.1


def test_an_out_of_range_value_is_stored_as_ardusub_stores_it_but_never_used_raw():
    params = ParameterStore()
    # @Range of JS_GAIN_DEFAULT is 0.1 .. 1.0: PARAM_SET keeps 5 as ArduSub does ...
    assert params.set_from_mavlink("JS_GAIN_DEFAULT", 5.0) == 5.0
    # ... but init_joystick() starts on the step nearest the middle of [min, max].
    assert P.joystick_gain_at_boot(params) == pytest.approx(0.5)
    assert Autopilot(params).joystick.gain == pytest.approx(0.5)
    params.set_from_mavlink("JS_GAIN_STEPS", 1)
    params.set_from_mavlink("JS_GAIN_DEFAULT", -5.0)
    assert P.joystick_gain_at_boot(params) == pytest.approx(0.25)  # constrained to JS_GAIN_MIN
    params.set_from_mavlink("JS_GAIN_STEPS", -3)
    assert P.joystick_gain_at_boot(params) == pytest.approx(0.25)
    assert params["JS_GAIN_STEPS"] == 1  # saved as 1, as init_joystick() does
    params.set_from_mavlink("JS_GAIN_MIN", -2.0)
    params.set_from_mavlink("JS_GAIN_DEFAULT", 0.05)
    assert P.joystick_gain_at_boot(params) == pytest.approx(0.1)  # never below 0.1


def test_gain_buttons_repair_the_gain_limits_and_stay_within_them():
    params = ParameterStore()
    params.set_from_mavlink("JS_GAIN_MAX", 50.0)
    params.set_from_mavlink("JS_GAIN_MIN", -3.0)
    params.set_from_mavlink("JS_GAIN_STEPS", 40)
    ap = Autopilot(params)
    gains = []
    for _ in range(15):
        ap.manual_control(0, 0, 500, 0, 1 << GAIN_INC_BUTTON)
        ap.manual_control(0, 0, 500, 0, 0)
        gains.append(ap.joystick.gain)
    # set_and_save(constrain(...)): min to [0.1, 0.8], max to [min, 1], steps to [1, 10].
    assert params["JS_GAIN_MIN"] == pytest.approx(0.1)
    assert params["JS_GAIN_MAX"] == pytest.approx(1.0)
    assert params["JS_GAIN_STEPS"] == 10
    assert max(gains) == pytest.approx(1.0) and all(0.1 <= g <= 1.0 for g in gains)
    assert gains[0] > 0.5  # the button did step the gain: the check can fail


def _recv(client, kind, timeout=3.0, condition=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = client.recv_match(type=kind, blocking=True, timeout=0.2)
        if msg is not None and (condition is None or condition(msg)):
            return msg
    return None


def test_param_set_over_mavlink_answers_as_ardusub():
    sim = Simulator()
    tcp = TcpServer("127.0.0.1", 0)
    server = SimulatorServer(sim, [tcp], speedup=1.0)
    server.start()
    client = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp.port}", source_system=255)
    try:
        assert client.wait_heartbeat(timeout=5) is not None
        real32 = mavlink.MAV_PARAM_TYPE_REAL32

        def echo_of(name):
            return _recv(client, "PARAM_VALUE", condition=lambda p: p.param_id == name)

        # -inf (what -1e40 becomes as float32 on the wire): ignored, no PARAM_VALUE.
        client.mav.param_set_send(1, 1, b"JS_GAIN_DEFAULT", -math.inf, real32)
        assert echo_of("JS_GAIN_DEFAULT") is None
        client.mav.param_request_read_send(1, 1, b"JS_GAIN_DEFAULT", -1)
        assert echo_of("JS_GAIN_DEFAULT").param_value == pytest.approx(0.5)
        # Out of @Range but finite: stored and echoed to every link with index 65535.
        client.mav.param_set_send(1, 1, b"JS_GAIN_DEFAULT", 5.0, real32)
        echo = echo_of("JS_GAIN_DEFAULT")
        assert echo.param_value == 5.0 and echo.param_index == 65535
        assert echo.param_type == real32
        # An integer parameter: AP_Param's conversion, the echo carries the stored value.
        client.mav.param_set_send(1, 1, b"BTN15_FUNCTION", 1e9, mavlink.MAV_PARAM_TYPE_INT8)
        assert echo_of("BTN15_FUNCTION").param_value == 127.0
        client.mav.param_set_send(1, 1, b"FS_GCS_ENABLE", 2.7, mavlink.MAV_PARAM_TYPE_INT8)
        assert echo_of("FS_GCS_ENABLE").param_value == 2.0
        # A rebooted vehicle starts with the clamped gain, not 5.
        sim.reboot()
        assert sim.autopilot.joystick.gain == pytest.approx(0.5)
    finally:
        client.close()
        server.close()

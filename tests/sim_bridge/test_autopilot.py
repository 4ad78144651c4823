"""The ArduSub emulation's pure logic: mixer, pilot input, modes, arming, failsafes, params."""

import numpy as np
import pytest

from sim_bridge.autopilot import Autopilot, Mode, MotorInputs, NavigationEstimate, ParameterStore
from sim_bridge.autopilot.mixing import (
    VECTORED_6DOF_FACTORS,
    MixerSettings,
    mix_vectored_6dof,
    motor_pwm,
    thrust_to_pwm,
)
from sim_bridge.autopilot.pilot import (
    CH_FORWARD,
    JoystickState,
    RcInput,
    manual_control_to_overrides,
)


def _nav(position=True, altitude=-2.0):
    return NavigationEstimate(
        rpy=np.zeros(3),
        gyro=np.zeros(3),
        altitude=altitude,
        climb_rate=0.0,
        position_ned=np.array([0.0, 0.0, -altitude]) if position else None,
        velocity_ned=np.zeros(3) if position else None,
    )


def _booted(position=True):
    ap = Autopilot()
    ap.update(0.0, _nav(position))
    return ap


def test_manual_full_forward_at_boot_gain_gives_the_documented_pwms():
    ap = _booted()
    assert ap.arm()
    ap.manual_control(1000, 0, 500, 0)
    pwm = ap.update(0.02, _nav())
    # facts 4: x=1000 at gain 0.5 -> ch5 1700 -> motors 1,2 at 1300 and 3,4 at 1700.
    np.testing.assert_array_equal(pwm, [1300, 1300, 1700, 1700, 1500, 1500, 1500, 1500])


def test_mixer_matches_the_ap_motors6dof_formula_for_random_inputs():
    rng = np.random.default_rng(0)
    settings = MixerSettings()
    for _ in range(200):
        roll, pitch, yaw, fwd, lat = rng.uniform(-1, 1, 5)
        thr = rng.uniform(0, 1)
        f = VECTORED_6DOF_FACTORS
        thr_b = 2 * (thr - 0.5)
        rpt = roll * f[:, 0] + pitch * f[:, 1] + thr_b * f[:, 3]
        yfl = yaw * f[:, 2] + fwd * f[:, 4] + lat * f[:, 5]
        out = np.clip(rpt / max(1, np.abs(rpt).max()) + yfl / max(1, np.abs(yfl).max()), -1, 1)
        expected = np.floor(np.where(out > 0, 1500 + out * 400, 1500 + out * 400))
        pwm = motor_pwm(MotorInputs(roll, pitch, yaw, thr, fwd, lat), settings, armed=True)
        np.testing.assert_array_equal(pwm, expected)


def test_saturated_groups_are_normalised_separately():
    settings = MixerSettings()
    pwm = motor_pwm(MotorInputs(yaw=1.0, forward=1.0, throttle=1.0, roll=1.0), settings, True)
    assert pwm.min() >= 1100 and pwm.max() <= 1900
    # yaw+forward on motor 4 is 2 before normalisation: it must saturate, not exceed.
    assert pwm[3] == 1900


def test_motor_directions_reverse_single_motors():
    settings = MixerSettings(directions=(1, -1, 1, 1, 1, 1, 1, 1))
    pwm = motor_pwm(MotorInputs(forward=0.5), settings, armed=True)
    assert pwm[0] == 1300 and pwm[1] == 1700


def test_disarmed_motors_sit_at_1500_whatever_the_sticks():
    ap = _booted()
    ap.manual_control(1000, -1000, 0, 1000)
    np.testing.assert_array_equal(ap.update(0.02, _nav()), [1500] * 8)


def test_manual_control_z_500_is_neutral_and_zero_is_full_down():
    ap = _booted()
    ap.manual_control(0, 0, 500, 0)
    assert ap.rc.pwm(2) == 1500
    ap.manual_control(0, 0, 0, 0)
    assert ap.rc.pwm(2) == 1300  # gain 0.5: 0.4 * 0 + (1500 - 200)
    ap.joystick.gain = 1.0
    ap.manual_control(0, 0, 0, 0)
    assert ap.rc.pwm(2) == 1100


def test_gain_buttons_step_between_min_and_max():
    ap = _booted()
    ap.manual_control(0, 0, 500, 0, buttons=1 << 11)  # BTN11 = gain_inc
    ap.manual_control(0, 0, 500, 0, buttons=0)
    assert ap.joystick.gain == pytest.approx(0.75)
    for _ in range(5):
        ap.manual_control(0, 0, 500, 0, buttons=1 << 11)
        ap.manual_control(0, 0, 500, 0, buttons=0)
    assert ap.joystick.gain == pytest.approx(1.0)
    ap.manual_control(1000, 0, 500, 0)
    assert ap.rc.pwm(4) == 1900


def test_arm_and_mode_buttons_act_on_press_only():
    ap = _booted()
    ap.manual_control(0, 0, 500, 0, buttons=1 << 6)  # arm
    assert ap.armed
    ap.manual_control(0, 0, 500, 0, buttons=(1 << 6) | (1 << 3))  # held arm + stabilize
    assert ap.mode == Mode.STABILIZE
    ap.manual_control(0, 0, 500, 0, buttons=1 << 4)  # disarm
    assert not ap.armed


def test_rc_override_65535_ignores_and_zero_releases_keeping_last_value():
    rc = RcInput(override_time=3.0)
    rc.apply_rc_channels_override([1600] * 8 + [0] * 10, now=0.0)
    rc.update(0.0)
    rc.apply_rc_channels_override([65535, 1700] + [65535] * 6 + [0] * 10, now=0.1)
    rc.update(0.1)
    assert rc.pwm(0) == 1600 and rc.pwm(1) == 1700
    rc.apply_rc_channels_override([0] + [65535] * 7 + [0] * 10, now=0.2)
    rc.update(0.2)
    assert rc.pwm(0) == 1600  # released: no receiver, radio_in keeps its last value


def test_rc_override_expires_after_rc_override_time():
    rc = RcInput(override_time=3.0)
    rc.apply_rc_channels_override([1600] + [65535] * 7 + [0] * 10, now=0.0)
    rc.update(0.0)
    rc.apply_rc_channels_override([1800] + [65535] * 7 + [0] * 10, now=0.0)
    rc.override_time_set[0] = -10.0  # an old override
    rc.update(1.0)
    assert rc.pwm(0) == 1600


def test_pilot_input_timeout_disarms_after_three_seconds():
    ap = _booted()
    ap.manual_control(0, 0, 500, 0)
    assert ap.arm()
    t = 0.0
    while t < 2.9:
        t += 0.02
        ap.update(t, _nav())
    assert ap.armed and ap.system_status == 4
    while t < 3.1:
        t += 0.02
        ap.update(t, _nav())
    assert not ap.armed
    assert ap.system_status == 5  # CRITICAL while the failsafe is active
    assert (2, "Lost manual control") in ap.status_texts


def test_pilot_input_failsafe_off_keeps_the_vehicle_armed():
    ap = Autopilot(ParameterStore({"FS_PILOT_INPUT": 0}))
    ap.update(0.0, _nav())
    ap.arm()
    ap.update(10.0, _nav())
    assert ap.armed


def test_gcs_failsafe_fires_only_after_a_gcs_was_seen():
    ap = Autopilot(ParameterStore({"FS_PILOT_INPUT": 0}))
    ap.update(0.0, _nav())
    ap.arm()
    ap.update(20.0, _nav())
    assert ap.armed and not ap.failsafe.gcs
    ap.gcs_heartbeat()
    ap.update(24.0, _nav())
    assert ap.armed
    ap.update(25.1, _nav())
    assert not ap.armed and ap.failsafe.gcs
    assert any("heartbeat lost" in text for _, text in ap.status_texts)


def test_gcs_failsafe_depth_hold_action_changes_mode():
    ap = Autopilot(ParameterStore({"FS_PILOT_INPUT": 0, "FS_GCS_ENABLE": 3}))
    ap.update(0.0, _nav())
    ap.arm()
    ap.gcs_heartbeat()
    ap.update(6.0, _nav())
    assert ap.armed and ap.mode == Mode.ALT_HOLD


def test_guided_and_poshold_need_a_position_estimate():
    ap = _booted(position=False)
    assert not ap.set_mode(Mode.GUIDED)
    assert not ap.set_mode(Mode.POSHOLD)
    assert any("GUIDED requires position" in text for _, text in ap.status_texts)
    assert ap.set_mode(Mode.ALT_HOLD)
    ap2 = _booted(position=True)
    assert ap2.set_mode(Mode.GUIDED) and ap2.base_mode & 8


def test_unknown_and_unemulated_modes_are_refused():
    ap = _booted()
    assert not ap.set_mode(42)
    assert not ap.set_mode(Mode.ACRO)
    assert ap.mode == Mode.MANUAL


def test_prearm_needs_a_disarm_button_unless_forced():
    ap = Autopilot(ParameterStore({"BTN4_FUNCTION": 0}))
    ap.update(0.0, _nav())
    assert not ap.arm()
    assert any("disarm" in text for _, text in ap.status_texts)
    assert ap.arm(force=True)


def test_heartbeat_base_mode_and_status_follow_arming():
    ap = _booted()
    assert (ap.base_mode, ap.system_status) == (81, 3)
    ap.arm()
    assert (ap.base_mode, ap.system_status) == (209, 4)


def test_guided_setpoints_outside_guided_or_non_finite_are_refused():
    ap = _booted()
    assert not ap.set_guided_target(np.zeros(3), None, None, None)
    ap.set_mode(Mode.GUIDED)
    assert not ap.set_guided_target(np.array([np.nan, 0.0, 1.0]), None, None, None)
    assert ap.set_guided_target(np.array([1.0, 0.0, 2.0]), None, None, None)


def test_guided_velocity_target_times_out_to_a_stop():
    ap = _booted()
    ap.arm()
    ap.manual_control(0, 0, 500, 0)
    ap.set_mode(Mode.GUIDED)
    ap.set_guided_target(None, np.array([0.5, 0.0, 0.0]), None, None)
    ap.update(1.0, _nav())
    assert ap.guided.kind == "velocity"
    ap.manual_control(0, 0, 500, 0)
    ap.update(3.5, _nav())
    assert ap.guided.kind == "position"


def test_parameter_store_rejects_unknown_names_and_out_of_range_values():
    params = ParameterStore()
    with pytest.raises(ValueError, match="unknown parameter"):
        params.set("NOT_A_PARAM", 1)
    with pytest.raises(ValueError, match="FS_PILOT_TIMEOUT"):
        params.set("FS_PILOT_TIMEOUT", 100.0)
    assert params.set_from_mavlink("NOT_A_PARAM", 1.0) is None
    assert params.set_from_mavlink("FS_GCS_ENABLE", float("nan")) is None
    assert params.set_from_mavlink("FS_GCS_ENABLE", 2.7) == 2.0  # AP_Param: +0.01, truncated
    assert all(len(name) <= 16 for name in params.names)


def test_parameter_defaults_are_ardusubs():
    p = ParameterStore()
    assert p["FS_PILOT_INPUT"] == 2 and p["FS_PILOT_TIMEOUT"] == 3.0
    assert p["FS_GCS_ENABLE"] == 2 and p["FS_GCS_TIMEOUT"] == 5.0
    assert p["JS_GAIN_DEFAULT"] == 0.5 and p["SR0_EXTRA1"] == 10 and p["SR0_POSITION"] == 3
    assert p["FRAME_CONFIG"] == 2 and p["MOT_PWM_MIN"] == 1100 and p["SYSID_MYGCS"] == 255


def _reference_manual_control_transform(gain, x, y, z, r, s, t, throttle_gain):
    """transform_manual_control_to_rc_override() in numpy float32 with C truncation."""
    f32 = np.float32
    rpy_scale = f32(0.4) * f32(gain)
    throttle_scale = f32(0.8) * f32(gain) * f32(throttle_gain)
    throttle_base = int(np.trunc(f32(1500) - f32(500) * throttle_scale))

    def pwm(value):
        return min(max(int(np.trunc(f32(value))), 1100), 1900)

    return [
        pwm(f32(s) + f32(0.0) + 1500),
        pwm(f32(t) + f32(0.0) + 1500),
        pwm(f32(z) * throttle_scale + throttle_base),
        pwm(f32(r) * rpy_scale + 1500),
        pwm(f32(x) * rpy_scale + 1500),
        pwm(f32(y) * rpy_scale + 1500),
    ]


def test_manual_control_transform_equals_float32_arithmetic_over_the_stick_range():
    rng = np.random.default_rng(5)
    for gain in (0.25, 0.5, 0.7, 1.0, float(rng.uniform(0.1, 1.0))):
        for throttle_gain in (1.0, 0.7, float(rng.uniform(0.5, 4.0))):
            for _ in range(300):
                x, y, r, s, t = rng.integers(-1000, 1001, 5).tolist()
                z = int(rng.integers(0, 1001))
                joystick = JoystickState(gain=gain)
                got = manual_control_to_overrides(joystick, x, y, z, r, s, t, throttle_gain)
                want = _reference_manual_control_transform(gain, x, y, z, r, s, t, throttle_gain)
                assert got[:6] == want


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), 3.0, -7.5])
def test_motor_pwm_equals_the_array_mixer_also_for_non_finite_and_saturated_inputs(bad):
    rng = np.random.default_rng(6)
    settings = [
        MixerSettings(),
        MixerSettings(pwm_min=1200, pwm_max=1750, directions=(1, -1, 1, 1, -1, 1, 1, -1)),
        MixerSettings(throttle_thrust_max=0.6, output_limited=0.7),
    ]
    for _ in range(300):
        values = rng.uniform(-1.2, 1.2, 6)
        values[3] = rng.uniform(-0.1, 1.1)
        values[rng.integers(6)] = bad
        inputs = MotorInputs(*values)
        max_throttle = float(rng.choice([1.0, 0.4]))
        for s in settings:
            expected = thrust_to_pwm(mix_vectored_6dof(inputs, s, max_throttle), s)
            got = motor_pwm(inputs, s, True, max_throttle)
            assert got.dtype == expected.dtype
            np.testing.assert_array_equal(got, expected)


def test_a_parameter_set_from_python_reaches_mixer_and_gains_at_the_next_step():
    ap = _booted()
    ap.arm()
    ap.manual_control(500, 0, 500, 0)
    before = ap.update(0.02, _nav()).copy()
    ap.params.set("MOT_1_DIRECTION", -1)
    ap.params.set("ATC_RAT_RLL_P", 0.05)
    ap.manual_control(500, 0, 500, 0)
    after = ap.update(0.04, _nav())
    assert before[0] - 1500 == -(after[0] - 1500) != 0
    np.testing.assert_array_equal(after[1:], before[1:])
    assert ap.attitude.rate_pids[0].kp == 0.05
    assert ap.mixer_settings().directions[0] == -1.0


def test_rc_overrides_latch_until_they_expire_and_then_keep_the_last_value():
    rc = RcInput(override_time=1.0)
    rc.set_override(CH_FORWARD, 1700, now=0.0)
    rc.update(0.5)
    assert rc.pwm(CH_FORWARD) == 1700 and isinstance(rc.pwm(CH_FORWARD), int)
    rc.set_override(CH_FORWARD, 1200, now=0.6)
    rc.update(1.8)  # expired unseen: radio_in keeps the value it latched last
    assert rc.pwm(CH_FORWARD) == 1700
    rc.set_override(CH_FORWARD, 1300, now=2.0)
    rc.update(2.5)
    rc.update(9.0)
    assert rc.pwm(CH_FORWARD) == 1300

"""The in-process simulator through the autopilot: directions, depth hold, GUIDED, lockstep."""

import time

import numpy as np
import pytest
from pymavlink import mavutil

from manta.model import frames
from sim_bridge.simulator import Simulator, SimulatorServer
from sim_bridge.transport import TcpServer

# The served vehicle's start-up emulation off (its own tests: test_startup.py).
READY_AT_BOOT = {"SIM_AHRS_ALIGN": 0.0, "SIM_POS_DELAY": 0.0, "SIM_BATT_DELAY": 0.0}


def _fly(sim, seconds, **pilot):
    for _ in range(round(seconds / sim.control_period)):
        sim.apply_pilot_input(**pilot)
        sim.step()


@pytest.mark.parametrize(
    ("mode", "axis", "index", "sign"),
    [
        ("STABILIZE", "forward", 0, +1),  # world x forward
        ("STABILIZE", "lateral", 1, -1),  # ArduSub lateral + is right = world -y
        ("MANUAL", "throttle", 2, +1),  # up
        ("STABILIZE", "yaw", None, -1),  # ArduSub yaw + is clockwise = world yaw -
    ],
)
def test_vehicle_moves_in_the_commanded_direction(mode, axis, index, sign):
    sim = Simulator()
    assert sim.arm() and sim.set_mode(mode)
    start = sim.true_state()
    _fly(sim, 2.0, **{axis: 0.6})
    end = sim.true_state()
    if index is None:
        change = frames.wrap_angle(end.rpy[2] - start.rpy[2])
    else:
        change = end.position[index] - start.position[index]
    assert sign * change > 0.2


@pytest.mark.parametrize(("axis", "index"), [("roll", 0), ("pitch", 1)])
def test_manual_roll_and_pitch_inputs_rotate_the_vehicle_as_ardusub_means(axis, index):
    sim = Simulator()
    assert sim.arm()
    _fly(sim, 0.6, **{axis: 0.5})
    rpy_ned = frames.euler_world_flu_to_ned_frd(sim.true_state().rpy)
    assert rpy_ned[index] > 0.05  # FRD roll right / pitch up


def test_stabilize_holds_roll_and_pitch_level_while_driving():
    sim = Simulator()
    sim.arm()
    sim.set_mode("STABILIZE")
    _fly(sim, 4.0, forward=0.8, lateral=0.3)
    assert np.all(np.abs(sim.true_state().rpy[:2]) < 0.1)


@pytest.mark.parametrize(("axis", "index"), [("roll", 0), ("pitch", 1)])
def test_stabilize_tilt_step_holds_the_target_and_returns_level_without_overshoot(axis, index):
    sim = Simulator()
    sim.arm()
    sim.set_mode("STABILIZE")
    # MANUAL_CONTROL s/t are not scaled by the gain: 111 -> 1611 us -> 0.2775 x 45 deg
    target = 0.2775 * np.radians(45.0)
    tilt = []
    for k in range(500):
        sim.apply_pilot_input(**{axis: 0.111 if k < 250 else 0.0})
        sim.step()
        tilt.append(frames.euler_world_flu_to_ned_frd(sim.true_state().rpy)[index])
    held, released = np.array(tilt[:250]), np.array(tilt[250:])
    assert abs(held[-1] - target) < np.radians(0.5)
    assert held.max() < target + np.radians(0.5)
    assert abs(released[-1]) < np.radians(0.2)
    assert released.min() > -np.radians(0.2)  # back to level without swinging through it


@pytest.mark.slow
def test_alt_hold_depth_step_settles_without_oscillation():
    sim = Simulator()
    sim.arm()
    sim.set_mode("ALT_HOLD")
    _fly(sim, 2.0)
    target = sim.nav.altitude - 1.0
    sim.autopilot.set_depth_target(target)
    altitudes = []
    for _ in range(750):
        sim.apply_pilot_input()
        sim.step()
        altitudes.append(sim.nav.altitude)
    altitudes = np.array(altitudes)
    assert abs(altitudes[-1] - target) < 0.03
    assert target - altitudes.min() < 0.06  # overshoot under 6 % of the step
    error = altitudes - target
    crossings = np.count_nonzero(np.diff(np.sign(error[np.abs(error) > 0.01])) != 0)
    assert crossings <= 1


@pytest.mark.slow
def test_guided_position_setpoint_settles_without_oscillation():
    sim = Simulator()
    sim.arm()
    sim.apply_pilot_input()
    sim.step()
    assert sim.set_mode("GUIDED")
    target = np.array([2.0, 1.0, sim.nav.position_ned[2] + 0.5])
    assert sim.autopilot.set_guided_target(target, None, 0.4, None)
    positions = []
    for _ in range(900):
        sim.apply_pilot_input()
        sim.step()
        positions.append(sim.nav.position_ned.copy())
    positions = np.array(positions)
    assert np.linalg.norm(positions[-1] - target) < 0.05
    along = positions[:, :2] @ target[:2] / np.linalg.norm(target[:2])
    assert along.max() - np.linalg.norm(target[:2]) < 0.1
    assert abs(frames.wrap_angle(sim.nav.rpy[2] - 0.4)) < 0.05


def test_navigation_estimate_is_the_frames_conversion_of_the_sensor_reading():
    sim = Simulator()
    sim.reset(rpy=(0.0, 0.0, 2.9))  # turning from here takes the yaw through +-pi
    sim.arm()
    sim.set_mode("MANUAL")
    yaws = []
    for k in range(150):
        sim.apply_pilot_input(forward=0.4, yaw=0.5, roll=0.3 if k < 60 else -0.2, throttle=0.2)
        sim.step()
        reading, nav = sim.plant.sensors(), sim.nav
        altitude = (sim.config.ground_pressure_pa - reading.pressure_pa) / (
            9800.0 * sim.autopilot.params["BARO_SPEC_GRAV"]
        )
        velocity_ned = frames.world_to_ned(reading.velocity_world)
        position_ned = frames.world_to_ned(reading.position_world)
        position_ned[2] = -altitude
        np.testing.assert_array_equal(nav.rpy, frames.euler_world_flu_to_ned_frd(reading.rpy))
        np.testing.assert_array_equal(nav.gyro, frames.flu_to_frd(reading.angular_velocity_body))
        np.testing.assert_array_equal(nav.velocity_ned, velocity_ned)
        np.testing.assert_array_equal(nav.position_ned, position_ned)
        assert nav.altitude == altitude and nav.climb_rate == -velocity_ned[2]
        yaws.append(nav.rpy[2])
    assert max(yaws) > 3.0 and min(yaws) < -3.0  # wrapped angles were compared


def test_pilot_input_timeout_disarms_the_simulated_vehicle():
    sim = Simulator()
    sim.apply_pilot_input()
    sim.arm()
    sim.step(2.9)
    assert sim.autopilot.armed
    sim.step(0.2)
    assert not sim.autopilot.armed and sim.autopilot.system_status == 5


def test_bad_pilot_input_and_step_raise_naming_the_field():
    sim = Simulator()
    with pytest.raises(ValueError, match="forward"):
        sim.apply_pilot_input(forward=1.5)
    with pytest.raises(ValueError, match="yaw"):
        sim.apply_pilot_input(yaw=float("nan"))
    with pytest.raises(ValueError, match="dt"):
        sim.step(0.013)
    with pytest.raises(ValueError, match="mode"):
        sim.set_mode("HOVER")


def test_reset_returns_to_boot_state():
    sim = Simulator()
    sim.arm()
    _fly(sim, 1.0, forward=0.5)
    sim.reset(position=(1.0, 2.0, -3.0))
    assert not sim.autopilot.armed and sim.time == 0.0
    np.testing.assert_allclose(sim.true_state().position, [1.0, 2.0, -3.0])


COMMANDS = [dict(forward=0.5), dict(forward=0.5, yaw=0.3), dict(throttle=-0.4, lateral=0.6)]


def _command_at(step):
    return COMMANDS[(step // 25) % len(COMMANDS)]


@pytest.mark.slow
def test_live_lockstep_path_matches_the_in_process_path():
    steps = 150
    reference = Simulator()
    reference.apply_pilot_input()
    reference.step()  # the live client's first neutral frame clocks one disarmed step
    reference.arm()
    reference.set_mode("STABILIZE")
    expected = []
    for k in range(steps):
        reference.apply_pilot_input(**_command_at(k))
        reference.step()
        expected.append(reference.nav.position_ned.copy())

    live = Simulator(params=READY_AT_BOOT)  # compared step for step with in-process
    tcp = TcpServer("127.0.0.1", 0)
    server = SimulatorServer(live, [tcp], lockstep=True)
    server.start()
    try:
        m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp.port}", source_system=255)
        m.wait_heartbeat(timeout=5)
        m.mav.command_long_send(1, 1, 511, 0, 32, 20000, 0, 0, 0, 0, 0)  # LOCAL_POSITION_NED
        m.mav.manual_control_send(1, 0, 0, 500, 0, 0)  # first frame: step 0 at neutral
        m.arducopter_arm()
        m.set_mode("STABILIZE")
        acks = 0
        while acks < 2:
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=5)
            assert ack is not None
            acks += ack.command in (176, 400)
        got = {}
        offset = live.steps
        for k in range(steps):
            c = {**dict(forward=0, lateral=0, throttle=0, yaw=0), **_command_at(k)}
            m.mav.manual_control_send(
                1,
                round(c["forward"] * 1000),
                round(c["lateral"] * 1000),
                round((c["throttle"] + 1) * 500),
                round(c["yaw"] * 1000),
                0,
            )
            want_ms = round((offset + k + 1) * 20)
            deadline = time.monotonic() + 5
            while want_ms not in got and time.monotonic() < deadline:
                msg = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
                if msg is not None:
                    got[msg.time_boot_ms] = np.array([msg.x, msg.y, msg.z])
            assert want_ms in got
        m.close()
    finally:
        server.close()
    live_path = np.array([got[round((offset + k + 1) * 20)] for k in range(steps)])
    reference_path = np.array(expected)
    # Same commands, same autopilot code: only the float32 of the wire separates them.
    assert np.abs(live_path - reference_path).max() < 1e-5
    assert np.linalg.norm(reference_path[-1] - reference_path[0]) > 0.3


def test_lockstep_steps_each_pilot_frame_of_one_read_before_the_next_message():
    inputs = [dict(forward=0.8), dict(forward=-0.6, yaw=0.4), dict(throttle=0.7), dict()]
    reference = Simulator()
    reference.apply_pilot_input()
    reference.step()  # the neutral frame steps disarmed, then the arm command applies
    reference.arm()
    expected = []
    for command in inputs:
        reference.apply_pilot_input(**command)
        reference.step()
        expected.append(reference.autopilot.pwm.tolist())

    live = Simulator(params=READY_AT_BOOT)  # compared step for step with in-process
    tcp = TcpServer("127.0.0.1", 0)
    server = SimulatorServer(live, [tcp], lockstep=True)
    server.start()
    try:
        m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp.port}", source_system=255)
        m.wait_heartbeat(timeout=5)
        m.mav.command_long_send(1, 1, 511, 0, 36, 20000, 0, 0, 0, 0, 0)  # SERVO_OUTPUT_RAW
        assert m.recv_match(type="COMMAND_ACK", blocking=True, timeout=5).command == 511

        def frame(forward=0.0, lateral=0.0, throttle=0.0, yaw=0.0):
            x, y, r = round(forward * 1000), round(lateral * 1000), round(yaw * 1000)
            return m.mav.manual_control_encode(1, x, y, round((throttle + 1) * 500), r, 0)

        messages = [frame(), m.mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)]
        messages += [frame(**command) for command in inputs]
        m.write(b"".join(msg.pack(m.mav) for msg in messages))  # one write, one read
        got = {}
        deadline = time.monotonic() + 5
        while len(inputs) + 1 not in got and time.monotonic() < deadline:
            msg = m.recv_match(type="SERVO_OUTPUT_RAW", blocking=True, timeout=0.5)
            if msg is not None:
                got[round(msg.time_usec / 20000)] = [
                    getattr(msg, f"servo{i}_raw") for i in range(1, 9)
                ]
        m.close()
    finally:
        server.close()
    assert got.get(1) == [1500] * 8  # the first period ran disarmed
    assert [got.get(k + 2) for k in range(len(inputs))] == expected
    assert expected[0] != expected[1]  # the frames differ: each got its own period

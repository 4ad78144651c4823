"""The served simulator boots as real ArduSub does (SITL, observed): estimate invalid for a
while, ATTITUDE.yaw exactly 0 until the heading alignment, then a jump to the true
heading; LOCAL_POSITION_NED absent until the position source is up; arming refused
(COMMAND_ACK FAILED + STATUSTEXT "PreArm: ..." / "Arm: ...") while not ready. Real
sockets, real pymavlink."""

from __future__ import annotations

import math
import time

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink

from sim_bridge.autopilot import Autopilot, NavigationEstimate
from sim_bridge.simulator import Simulator, SimulatorServer
from sim_bridge.transport import TcpServer

TRUE_YAW_NED = -2.0  # rad: far from 0, so the alignment jump shows


def _serve(params: dict, speedup: float = 2.0):
    sim = Simulator(params=params)
    # world yaw +2 rad = NED yaw -2 rad
    sim.reset(rpy=(0.0, 0.0, -TRUE_YAW_NED))
    tcp = TcpServer("127.0.0.1", 0)
    server = SimulatorServer(sim, [tcp], speedup=speedup)
    server.start()
    client = mavutil.mavlink_connection(f"tcp:127.0.0.1:{tcp.port}", source_system=255)
    return sim, server, client


def _arm_result(client, timeout=3.0):
    client.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
    deadline = time.monotonic() + timeout
    texts = []
    while time.monotonic() < deadline:
        msg = client.recv_match(type=["COMMAND_ACK", "STATUSTEXT"], blocking=True, timeout=0.2)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT":
            texts.append(msg.text)
        elif msg.command == 400:
            # the texts of one arm attempt come in the same tick as its ACK
            end = time.monotonic() + 0.3
            while time.monotonic() < end:
                text = client.recv_match(type="STATUSTEXT", blocking=True, timeout=0.1)
                if text is not None:
                    texts.append(text.text)
            return msg.result, texts
    return None, texts


def test_estimate_heading_and_position_come_up_as_ardusub_does_and_arming_waits():
    sim, server, client = _serve({"SIM_AHRS_ALIGN": 2.0, "SIM_POS_DELAY": 4.0})
    try:
        assert client.wait_heartbeat(timeout=5) is not None
        early = []  # (sim time of boot ms, yaw, EKF flags seen so far, LPN seen)
        flags_seen, local_seen_at, texts = [], None, []
        client.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)  # arm at once
        refused = None
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and local_seen_at is None:
            msg = client.recv_match(blocking=True, timeout=0.2)
            if msg is None:
                continue
            kind = msg.get_type()
            if kind == "ATTITUDE":
                early.append((msg.time_boot_ms, msg.yaw))
            elif kind == "EKF_STATUS_REPORT":
                flags_seen.append((sim.time, msg.flags))
            elif kind == "LOCAL_POSITION_NED":
                local_seen_at = msg.time_boot_ms
            elif kind == "STATUSTEXT":
                texts.append(msg.text)
            elif kind == "COMMAND_ACK" and msg.command == 400 and refused is None:
                refused = msg.result
            client.mav.manual_control_send(1, 0, 0, 500, 0, 0)
        assert refused == mavlink.MAV_RESULT_FAILED, "an arm before the alignment must fail"
        assert any(t.startswith("PreArm: AHRS") for t in texts), texts
        before = [yaw for ms, yaw in early if ms < 1900]
        after = [yaw for ms, yaw in early if ms > 2100]
        assert before and all(yaw == 0.0 for yaw in before)  # exactly 0, as SITL shows
        assert after and abs(after[-1] - TRUE_YAW_NED) < 0.05  # the jump to the heading
        assert local_seen_at is not None and local_seen_at >= 3900
        first_flags = flags_seen[0][1]
        assert first_flags in (0, mavlink.EKF_UNINITIALIZED)
        aligned = [f for _, f in flags_seen if f & mavlink.EKF_ATTITUDE]
        assert aligned and aligned[0] & mavlink.EKF_CONST_POS_MODE  # no position yet
        assert "EKF3 IMU0 MAG0 initial yaw alignment complete" in texts
        # the position is up now: the flags say so, arming and GUIDED work
        ekf = client.recv_match(type="EKF_STATUS_REPORT", blocking=True, timeout=3)
        assert ekf.flags & mavlink.EKF_POS_HORIZ_REL and not ekf.flags & mavlink.EKF_CONST_POS_MODE
        result, _ = _arm_result(client)
        assert result == mavlink.MAV_RESULT_ACCEPTED
        client.set_mode("GUIDED")
        ack = client.recv_match(
            type="COMMAND_ACK", condition="COMMAND_ACK.command==176", blocking=True, timeout=3
        )
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    finally:
        client.close()
        server.close()


def test_guided_needs_position_and_a_weak_battery_refuses_the_arm_with_arm_prefix():
    sim, server, client = _serve(
        {"SIM_AHRS_ALIGN": 0.5, "SIM_POS_DELAY": 3.0, "SIM_BATT_DELAY": 2.0}, speedup=1.0
    )
    try:
        assert client.wait_heartbeat(timeout=5) is not None
        status = client.recv_match(
            type="SYS_STATUS",
            condition="SYS_STATUS.onboard_control_sensors_health & 2097152",  # AHRS
            blocking=True,
            timeout=5,
        )
        assert status is not None and sim.time < 2.0
        assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        client.set_mode("GUIDED")
        ack = client.recv_match(
            type="COMMAND_ACK", condition="COMMAND_ACK.command==176", blocking=True, timeout=3
        )
        assert ack.result == mavlink.MAV_RESULT_FAILED
        result, texts = _arm_result(client)
        assert result == mavlink.MAV_RESULT_FAILED and "Arm: Battery 1 unhealthy" in texts
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline and result != mavlink.MAV_RESULT_ACCEPTED:
            time.sleep(0.3)
            client.mav.manual_control_send(1, 0, 0, 500, 0, 0)
            result, texts = _arm_result(client)
        assert result == mavlink.MAV_RESULT_ACCEPTED and sim.time >= 2.0
    finally:
        client.close()
        server.close()


def test_in_process_autopilot_is_ready_at_boot_and_the_estimate_is_the_truth():
    """Benchmarks and learning arm at time 0 in-process: no start-up there."""
    nav = NavigationEstimate(
        rpy=np.array([0.1, -0.05, 1.3]),
        gyro=np.zeros(3),
        altitude=-2.0,
        climb_rate=0.0,
        position_ned=np.array([1.0, 2.0, 2.0]),
        velocity_ned=np.zeros(3),
    )
    ap = Autopilot()
    ap.update(0.0, nav)
    assert ap.nav is nav and ap.arm()
    booting = Autopilot()
    booting.emulate_startup = True
    booting.update(0.5, nav)
    assert booting.nav.rpy[2] == 0.0 and booting.nav.rpy[0] == 0.1
    assert booting.nav.position_ned is None and not booting.arm()
    booting.update(2.0, nav)  # aligned (SIM_AHRS_ALIGN 1.5), no position (SIM_POS_DELAY 2.5)
    assert math.isclose(booting.nav.rpy[2], 1.3) and booting.nav.position_ned is None
    assert booting.arm()
    booting.update(2.6, nav)
    assert booting.nav is nav


def test_a_teleport_reset_keeps_the_estimate_and_a_mavlink_reboot_boots_again():
    """Between learning trials the simulator resets the vehicle (autopilot.reset): the
    estimate stays valid; a reboot asked over MAVLink goes through the start-up again."""
    nav = NavigationEstimate(
        rpy=np.array([0.0, 0.0, 1.0]),
        gyro=np.zeros(3),
        altitude=-2.0,
        climb_rate=0.0,
        position_ned=np.zeros(3),
        velocity_ned=np.zeros(3),
    )
    ap = Autopilot()
    ap.emulate_startup = True
    ap.update(0.1, nav)
    assert not ap.ahrs_aligned
    for t in np.arange(0.1, 3.0, 0.02):
        ap.update(float(t), nav)
    assert ap.startup_complete
    ap.reset()
    ap.update(0.02, nav)
    assert ap.ahrs_aligned and ap.nav is nav and ap.arm()
    ap.disarm()
    ap.reset()
    ap.restart_startup()
    ap.update(0.02, nav)
    assert not ap.ahrs_aligned and ap.nav.rpy[2] == 0.0 and not ap.arm()

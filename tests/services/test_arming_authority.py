"""Arming authority, readiness and the link thread, with real processes: the simulator
(``python -m sim_bridge``, booting as ArduSub does), the controller
(``python -m services.controller --arm STABILIZE``), real MAVLink bytes (a pymavlink GCS,
a TCP relay that can cut the link) and real Zenoh (issue 17, defects 1, 2, 12, 13, 14).
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from manta import msgs
from manta.keys import Keys

from .conftest import free_port

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[2]


class Relay:
    """A TCP relay between the controller and the simulator that can cut the link:
    while cut it drops every connection and closes any new one at once."""

    def __init__(self, target_port: int) -> None:
        self.target_port = target_port
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = self.server.getsockname()[1]
        self.cut = threading.Event()
        self.stop = threading.Event()
        self.pairs: list[tuple[socket.socket, socket.socket]] = []
        self.lock = threading.Lock()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        self.server.settimeout(0.1)
        while not self.stop.is_set():
            try:
                client, _ = self.server.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            if self.cut.is_set():
                client.close()
                continue
            try:
                upstream = socket.create_connection(("127.0.0.1", self.target_port), timeout=2)
            except OSError:
                client.close()
                continue
            with self.lock:
                self.pairs.append((client, upstream))
            for a, b in ((client, upstream), (upstream, client)):
                threading.Thread(target=self._pump, args=(a, b), daemon=True).start()

    def _pump(self, source: socket.socket, sink: socket.socket) -> None:
        while not self.stop.is_set():
            try:
                data = source.recv(65536)
                if not data:
                    break
                sink.sendall(data)
            except OSError:
                break
        for sock in (source, sink):
            try:
                sock.close()
            except OSError:
                pass

    def cut_link(self) -> None:
        self.cut.set()
        with self.lock:
            pairs, self.pairs = self.pairs, []
        for pair in pairs:
            for sock in pair:
                try:
                    sock.shutdown(socket.SHUT_RDWR)
                except OSError:
                    pass
                sock.close()

    def restore(self) -> None:
        self.cut.clear()

    def close(self) -> None:
        self.stop.set()
        self.cut_link()
        self.server.close()


class Rig:
    """Simulator and controller processes for one vehicle, watched over Zenoh."""

    def __init__(self, hub, hub_endpoint, tmp_path, vehicle, sim_params=(), speedup=1.0):
        self.keys = Keys(vehicle)
        self.hub = hub
        self.hub_endpoint = hub_endpoint
        self.tmp_path = tmp_path
        self.vehicle = vehicle
        self.states: list[tuple[float, msgs.VehicleState]] = []
        self.commands: list[msgs.ControlCommand] = []
        self.logs: list[str] = []
        self.beats: list[tuple[float, int]] = []  # (arrival, pid)
        self.procs: list[subprocess.Popen] = []
        self.sim_port = free_port()
        command = [sys.executable, "-m", "sim_bridge", "--tcp", f"127.0.0.1:{self.sim_port}"]
        command += ["--udp-client", "", "--reach-udp", ""]  # nothing on fixed ports
        command += ["--speedup", str(speedup)]
        for param in sim_params:
            command += ["--param", param]
        self.sim = self._start(command, "sim")
        self._subscribe()
        self.controller: subprocess.Popen | None = None

    def _start(self, command, name) -> subprocess.Popen:
        log = open(self.tmp_path / f"{name}.log", "wb")  # noqa: SIM115 - closed with the process
        proc = subprocess.Popen(command, cwd=ROOT, stdout=log, stderr=subprocess.STDOUT)
        self.procs.append(proc)
        return proc

    def _subscribe(self) -> None:
        from foxglove_schemas_protobuf.Log_pb2 import Log

        def on_state(sample):
            self.states.append(
                (time.monotonic(), msgs.VehicleState.FromString(sample.payload.to_bytes()))
            )

        def on_cmd(sample):
            self.commands.append(msgs.ControlCommand.FromString(sample.payload.to_bytes()))

        def on_log(sample):
            self.logs.append(Log.FromString(sample.payload.to_bytes()).message)

        def on_beat(sample):
            beat = msgs.Heartbeat.FromString(sample.payload.to_bytes())
            self.beats.append((time.monotonic(), beat.pid))

        keys = self.keys
        self.subscribers = [
            self.hub.declare_subscriber(keys.vehicle_state, on_state),
            self.hub.declare_subscriber(keys.vehicle_cmd, on_cmd),
            self.hub.declare_subscriber(keys.log("controller"), on_log),
            self.hub.declare_subscriber(keys.heartbeat("controller"), on_beat),
        ]

    def controller_command(self, mavlink_port=None, extra=()):
        port = mavlink_port or self.sim_port
        return [
            sys.executable, "-m", "services.controller", "--vehicle", self.vehicle,
            "--zenoh-connect", self.hub_endpoint, "--mavlink", f"tcp:127.0.0.1:{port}", *extra,
        ]  # fmt: skip

    def start_controller(self, mavlink_port=None, extra=("--arm", "STABILIZE"), name="controller"):
        proc = self._start(self.controller_command(mavlink_port, extra), name)
        if self.controller is None:
            self.controller = proc
        return proc

    def last(self) -> msgs.VehicleState | None:
        return self.states[-1][1] if self.states else None

    def request(self, action, mode="", timeout=10.0) -> msgs.VehicleReply:
        payload, encoding = msgs.encode(msgs.VehicleRequest(action=action, mode=mode))
        replies = list(
            self.hub.get(
                self.keys.vehicle_request, payload=payload, encoding=encoding, timeout=timeout
            )
        )
        assert replies and replies[0].ok is not None, "no controller answered vehicle/request"
        return msgs.decode(replies[0].ok.payload.to_bytes(), str(replies[0].ok.encoding))

    def close(self) -> None:
        for subscriber in self.subscribers:
            subscriber.undeclare()
        for proc in reversed(self.procs):
            if proc.poll() is None:
                proc.send_signal(signal.SIGCONT)
                proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()

    def log_text(self, name="controller") -> str:
        return (self.tmp_path / f"{name}.log").read_text(errors="replace")


@pytest.fixture
def rig_factory(hub, hub_endpoint, tmp_path):
    rigs = []

    def make(vehicle, **kwargs) -> Rig:
        rig = Rig(hub, hub_endpoint, tmp_path, vehicle, **kwargs)
        rigs.append(rig)
        return rig

    yield make
    for rig in rigs:
        rig.close()


def armed_since(rig: Rig, t0: float) -> bool:
    return any(state.armed for at, state in rig.states if at >= t0)


def stays_disarmed(rig: Rig, seconds: float, wait_until) -> bool:
    t0 = time.monotonic()
    time.sleep(seconds)
    return not armed_since(rig, t0) and rig.last() is not None and not rig.last().armed


def gcs(port: int, sysid: int = 254):
    """A second MAVLink client (another GCS) on the simulator, once it listens."""
    deadline = time.monotonic() + 60.0
    while True:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=1).close()
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=sysid)
    assert link.wait_heartbeat(timeout=10) is not None
    return link


def test_arms_once_after_a_valid_estimate_and_never_again_on_its_own(rig_factory, wait_until):
    """Defects 1 and 13: no arming and no non-neutral command before the estimate is
    valid; after an operator DISARM, a GCS disarm and the pilot-input failsafe it stays
    disarmed until an explicit ARM."""
    rig = rig_factory("arm1", speedup=2.0)
    rig.start_controller()
    assert wait_until(lambda: rig.last() is not None and rig.last().armed, timeout_s=30.0), (
        rig.log_text()
    )
    # Readiness before authority: the simulator booted with no estimate (SIM_AHRS_ALIGN,
    # SIM_POS_DELAY), the controller published it invalid, and armed only once valid.
    states = [state for _, state in rig.states]
    first_armed = next(i for i, s in enumerate(states) if s.armed)
    assert any(not s.estimate_valid for s in states[:first_armed])
    assert all(not s.armed for s in states if not s.estimate_valid and s.link_up)
    assert states[first_armed].estimate_valid
    # Never a non-neutral command before armed (nor while the estimate was invalid).
    disarmed_stamps = {s.header.stamp_ns for s in states if not s.armed or not s.estimate_valid}
    early = [c for c in rig.commands if c.state_stamp_ns in disarmed_stamps]
    assert early and all(not any(c.channels) for c in early)
    assert wait_until(lambda: "armed (the autopilot's HEARTBEAT says so)" in rig.logs, 2.0)

    # An operator DISARM: disarmed, and it stays so (it re-armed 0.57 s later before).
    reply = rig.request(msgs.VehicleRequest.DISARM)
    assert reply.ok and not reply.armed
    assert stays_disarmed(rig, 3.0, wait_until)
    assert "operator DISARM request" in rig.last().failsafe
    assert rig.last().authority.startswith("disarmed")

    # Only an explicit ARM arms it again.
    reply = rig.request(msgs.VehicleRequest.ARM)
    assert reply.ok and reply.armed, reply.error

    # A GCS disarm (another MAVLink client): stays disarmed.
    link = gcs(rig.sim_port)
    try:
        link.mav.command_long_send(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)
        assert wait_until(lambda: not rig.last().armed, timeout_s=5.0)
        assert stays_disarmed(rig, 3.0, wait_until)
        assert "another GCS" in rig.last().failsafe
    finally:
        link.close()

    # The pilot-input failsafe (the controller hangs, its MANUAL_CONTROL stops for more
    # than FS_PILOT_TIMEOUT): the autopilot disarms; back, the controller stays disarmed.
    assert rig.request(msgs.VehicleRequest.ARM).armed
    rig.controller.send_signal(signal.SIGSTOP)
    time.sleep(2.5)  # 5 s simulated at x2
    rig.controller.send_signal(signal.SIGCONT)
    assert wait_until(lambda: rig.last() is not None and not rig.last().armed, timeout_s=5.0)
    assert stays_disarmed(rig, 3.0, wait_until)
    # Frozen, it also stopped reading: the simulator may have dropped the link (its send
    # buffer full), and the disarm is then seen when the link is back.
    reasons = ("Lost manual control", "heartbeat lost", "while the MAVLink link was down")
    assert any(reason in rig.last().failsafe for reason in reasons), rig.last().failsafe
    assert rig.controller.poll() is None


def test_a_refused_arm_is_reported_with_its_reason_and_retried(rig_factory, wait_until):
    """Defect 14: "Arm: Battery 1 unhealthy" (COMMAND_ACK FAILED) is reported as refused,
    with the autopilot's reason, retried with a backoff, and armed only when the HEARTBEAT
    says so."""
    rig = rig_factory("arm2", sim_params=("SIM_BATT_DELAY=7",))
    rig.start_controller()
    assert wait_until(lambda: rig.last() is not None and rig.last().armed, timeout_s=30.0), (
        rig.log_text()
    )
    refusals = [line for line in rig.logs if line.startswith("arm refused")]
    assert len(refusals) >= 2, rig.logs
    assert all("FAILED" in line and "Arm: Battery 1 unhealthy" in line for line in refusals)
    assert "retrying in 1 s" in refusals[0] and "retrying in 2 s" in refusals[1]
    assert any(s.authority.startswith("refused: arm FAILED") for _, s in rig.states)
    armed_at = next(at for at, s in rig.states if s.armed)
    refused_states = [at for at, s in rig.states if s.authority.startswith("refused")]
    assert max(refused_states) < armed_at
    assert "autopilot: COMMAND_ACK ARM_DISARM FAILED" in rig.logs
    assert "autopilot: Arm: Battery 1 unhealthy" in rig.logs


def test_a_12_s_link_cut_keeps_the_loop_and_it_stays_disarmed_after(rig_factory, wait_until):
    """Defect 2 (and 1, link return): the heartbeat and a stale vehicle/state go on through a
    12 s cut, with no restart; the autopilot disarms (failsafe) and the controller stays
    disarmed when the link is back."""
    rig = rig_factory("arm3", speedup=1.0)
    relay = Relay(rig.sim_port)
    try:
        rig.start_controller(mavlink_port=relay.port)
        assert wait_until(lambda: rig.last() is not None and rig.last().armed, timeout_s=30.0)
        pid = rig.controller.pid
        cut_at = time.monotonic()
        relay.cut_link()
        time.sleep(12.0)
        relay.restore()
        during = [(at, s) for at, s in rig.states if cut_at + 3.0 <= at <= cut_at + 12.0]
        assert during and all(not s.link_up and s.telemetry_age_s > 2.0 for _, s in during)
        times = [cut_at + 3.0] + [at for at, _ in during]
        gaps = [b - a for a, b in zip(times, times[1:], strict=False)]
        assert max(gaps) < 1.0  # vehicle/state kept coming (marked stale)
        beats = [at for at, beat_pid in rig.beats if at >= cut_at - 0.5]
        assert beats and all(p == pid for _, p in rig.beats)
        beat_gaps = [b - a for a, b in zip(beats, beats[1:], strict=False)]
        assert max(beat_gaps) < 1.0 and beats[-1] > cut_at + 11.5
        assert wait_until(lambda: rig.last().link_up and rig.last().estimate_valid, timeout_s=10)
        # The autopilot took its failsafe during the cut; the controller does not re-arm.
        assert stays_disarmed(rig, 3.0, wait_until), (rig.last(), rig.logs[-15:])
        assert rig.last().authority.startswith("disarmed")
        assert rig.controller.poll() is None and rig.controller.pid == pid
        assert "reconnected" in " ".join(rig.logs)
    finally:
        relay.close()


def test_a_second_controller_for_the_vehicle_refuses_to_drive(rig_factory, wait_until):
    """Defect 12 (one owner): the claim manta/<vehicle>/claim/controller/<zid>."""
    rig = rig_factory("arm4", speedup=2.0)
    first = rig.start_controller()
    assert wait_until(lambda: rig.last() is not None and rig.last().estimate_valid, timeout_s=30)
    second = rig.start_controller(name="controller2")
    assert second.wait(timeout=20) != 0
    text = rig.log_text("controller2")
    assert "already has a controller" in text and "refusing to drive it" in text
    assert first.poll() is None
    assert wait_until(lambda: rig.last().armed, timeout_s=10)  # the first one still drives


def _send(rig: Rig, x: float, y: float, z: float, timeout: float) -> subprocess.Popen:
    command = [sys.executable, "-m", "manta.cli.send", str(x), str(y), str(z),
               "--mavlink", f"tcp:127.0.0.1:{rig.sim_port}", "--timeout", str(timeout)]  # fmt: skip
    return subprocess.Popen(
        command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def _world_position(link) -> tuple[float, float, float]:
    message = link.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=10)
    assert message is not None, "the simulator never reported a position"
    return message.x, -message.y, -message.z


def test_manta_send_mavlink_waits_for_the_estimate_and_never_drives_a_disarmed_vehicle(
    rig_factory, wait_until
):
    """Defect 14 (manta send --mavlink): no GUIDED/ARM before the position estimate (it
    says why it waits, and gives up clearly); ARM checked by ACK and HEARTBEAT; a vehicle
    disarmed under it is not sent setpoints (exit 1, saying so)."""
    blind = rig_factory("send1", sim_params=("SIM_POS_DELAY=600",), speedup=2.0)
    proc = _send(blind, 1.0, 0.0, -2.0, timeout=4)
    out, _ = proc.communicate(timeout=60)
    assert proc.returncode == 1, out
    assert "waiting for the autopilot's position estimate" in out
    assert "no valid position estimate" in out and "GUIDED setpoint" not in out

    rig = rig_factory("send2", speedup=1.0)
    link = gcs(rig.sim_port)
    try:
        x, y, z = _world_position(link)
        proc = _send(rig, x + 0.8, y, z, timeout=60)
        out, _ = proc.communicate(timeout=90)
        assert proc.returncode == 0, out
        assert "arrived" in out and "COMMAND_ACK ARM_DISARM ACCEPTED" in out
        # Far away this time, and disarmed by another GCS on the way: it stops.
        x, y, z = _world_position(link)
        proc = _send(rig, x + 20.0, y, z, timeout=60)
        lines: list[str] = []
        reader = threading.Thread(target=lambda: lines.extend(proc.stdout), daemon=True)
        reader.start()
        assert wait_until(lambda: any("GUIDED setpoint" in line for line in lines), 20.0)
        time.sleep(1.0)
        link.mav.command_long_send(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)
        assert proc.wait(timeout=15) == 1
        reader.join(timeout=5)
        text = "".join(lines)
        assert "the vehicle disarmed" in text and "not streaming setpoints" in text, text
    finally:
        link.close()


def test_a_controller_the_supervisor_restarted_does_not_repeat_the_arm_of_its_first_start(
    rig_factory, wait_until
):
    """Defect 1 (restart): ``--arm`` is the operator's request for the first start; a
    controller restarted by the supervisor (MANTA_RESTARTS > 0) leaves a disarmed vehicle
    disarmed until an explicit ARM."""
    rig = rig_factory("arm6", speedup=2.0)
    log = open(rig.tmp_path / "restarted.log", "wb")  # noqa: SIM115 - closed below
    proc = subprocess.Popen(
        rig.controller_command(extra=("--arm", "STABILIZE")),
        cwd=ROOT,
        stdout=log,
        stderr=subprocess.STDOUT,
        env={**os.environ, "MANTA_RESTARTS": "1"},
    )
    rig.procs.append(proc)
    try:
        assert wait_until(lambda: rig.last() is not None and rig.last().estimate_valid, 40)
        assert stays_disarmed(rig, 4.0, wait_until)
        assert "--arm STABILIZE is not repeated" in rig.log_text("restarted")
        reply = rig.request(msgs.VehicleRequest.ARM)  # the operator's explicit request
        assert reply.ok and reply.armed, reply.error
        assert wait_until(lambda: rig.last().armed, timeout_s=15)
    finally:
        log.close()

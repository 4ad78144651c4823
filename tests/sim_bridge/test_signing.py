"""MAVLink2 signing on the live endpoint: real bytes from pymavlink clients over TCP.

A "foreign" client is any other program on the network: it spoofs the GCS's
sysid 255 but has no key (unsigned) or a wrong one.
"""

from __future__ import annotations

import hashlib
import os
import socket
import threading
import time

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import ardupilotmega as mavlink  # noqa: E402

from manta import mavlink_signing as signing  # noqa: E402
from sim_bridge.simulator import Simulator, SimulatorServer  # noqa: E402
from sim_bridge.transport import TcpServer  # noqa: E402

FORCE_ARM = 2989
FORCE_DISARM = 21196


@pytest.fixture
def served():
    sim = Simulator()
    tcp = TcpServer("127.0.0.1", 0)
    server = SimulatorServer(sim, [tcp], speedup=1.0)
    server.start()
    clients = []

    def connect(key: bytes | None = None, source_system: int = 255):
        client = mavutil.mavlink_connection(
            f"tcp:127.0.0.1:{tcp.port}", source_system=source_system
        )
        if key is not None:
            signing.enable_client_signing(client, key)
        clients.append(client)
        return client

    server.port = tcp.port
    yield server, connect
    for client in clients:
        client.close()
    server.close()


def _recv(client, kind, timeout=5.0, condition=None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = client.recv_match(type=kind, blocking=True, timeout=0.2)
        if msg is not None and (condition is None or condition(msg)):
            return msg
    return None


def _is_signed(msg) -> bool:
    return bool(msg.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED)


def _wait(predicate, timeout=5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return bool(predicate())


def _provision(client, key: bytes) -> None:
    """SETUP_SIGNING over a (still unsigned) link, then wait for signed telemetry."""
    assert client.wait_heartbeat(timeout=5) is not None
    signing.send_setup_signing(client, key, 1)
    assert _recv(client, "HEARTBEAT", condition=_is_signed) is not None


def _gcs_beat(client) -> None:
    client.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    client.mav.manual_control_send(1, 0, 0, 500, 0, 0)


def _arm(client, timeout=20.0) -> None:
    """Arm with retries: the served vehicle refuses while its start-up checks fail."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        _gcs_beat(client)
        client.mav.command_long_send(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0)
        ack = _recv(client, "COMMAND_ACK", timeout=1.0, condition=lambda a: a.command == 400)
        if ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED:
            return
        time.sleep(0.2)
    raise AssertionError("the signed client could not arm the vehicle")


def _rejected(server, reason: str) -> int:
    return server.endpoint.signing.rejected[reason]


def _write_key(tmp_path, content: bytes, mode: int = 0o600):
    path = tmp_path / "mavlink.key"
    path.write_bytes(content)
    path.chmod(mode)
    return path


def test_key_files_are_raw_hex_or_a_passphrase_hashed_as_mavproxy_does(tmp_path):
    raw = os.urandom(32)
    assert signing.load_key_file(_write_key(tmp_path, raw)) == raw
    assert signing.load_key_file(_write_key(tmp_path, raw.hex().encode() + b"\n")) == raw
    # MAVProxy: "signing setup PASSPHRASE" -> sha256(passphrase)
    phrase_key = signing.load_key_file(_write_key(tmp_path, b"correct horse battery\n"))
    assert phrase_key == hashlib.sha256(b"correct horse battery").digest()
    with pytest.raises(ValueError, match="chmod 600"):
        signing.load_key_file(_write_key(tmp_path, raw, mode=0o644))
    with pytest.raises(ValueError, match="empty"):
        signing.load_key_file(_write_key(tmp_path, b"\n"))
    with pytest.raises(ValueError, match="No such file"):
        signing.load_key_file(tmp_path / "missing.key")


def test_after_setup_signing_only_correctly_signed_commands_are_executed(served):
    server, connect = served
    key = os.urandom(32)
    setup = connect()
    _provision(setup, key)
    owner = connect(key)
    assert _recv(owner, "HEARTBEAT", condition=lambda m: m._signed) is not None
    foreign = connect()  # no key: what it sends is unsigned
    wrong = connect(os.urandom(32))  # signs with another key

    # Unsigned and wrongly signed ARM (even forced) are dropped before the handler.
    before_unsigned, before_bad = _rejected(server, "unsigned"), _rejected(server, "bad_signature")
    for _ in range(3):
        foreign.mav.command_long_send(1, 1, 400, 0, 1, FORCE_ARM, 0, 0, 0, 0, 0)
        wrong.mav.command_long_send(1, 1, 400, 0, 1, FORCE_ARM, 0, 0, 0, 0, 0)
    assert _wait(lambda: _rejected(server, "unsigned") >= before_unsigned + 3)
    assert _wait(lambda: _rejected(server, "bad_signature") >= before_bad + 3)
    assert not server.simulator.autopilot.armed
    assert _recv(foreign, "COMMAND_ACK", timeout=0.5) is None

    _arm(owner)
    assert server.simulator.autopilot.armed
    # A forced DISARM from either cannot stop it either.
    before = _rejected(server, "unsigned") + _rejected(server, "bad_signature")
    for _ in range(3):
        foreign.mav.command_long_send(1, 1, 400, 0, 0, FORCE_DISARM, 0, 0, 0, 0, 0)
        wrong.mav.command_long_send(1, 1, 400, 0, 0, FORCE_DISARM, 0, 0, 0, 0, 0)
    assert _wait(
        lambda: _rejected(server, "unsigned") + _rejected(server, "bad_signature") >= before + 6
    )
    assert server.simulator.autopilot.armed

    # MANUAL_CONTROL: the foreign full-forward stick never reaches the motors.
    owner.mav.command_long_send(
        1, 1, 176, 0, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 19, 0, 0, 0, 0, 0
    )
    owner.mav.command_long_send(
        1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
        mavlink.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, 50_000, 0, 0, 0, 0, 0,
    )  # fmt: skip
    assert _recv(owner, "HEARTBEAT", condition=lambda h: h.custom_mode == 19) is not None
    horizontal = []
    deadline = time.monotonic() + 1.0
    while time.monotonic() < deadline:
        owner.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        owner.mav.manual_control_send(1, 0, 0, 500, 0, 0)
        foreign.mav.manual_control_send(1, 1000, 0, 500, 0, 0)
        wrong.mav.manual_control_send(1, 1000, 0, 500, 0, 0)
        servo = _recv(owner, "SERVO_OUTPUT_RAW", timeout=0.2)
        if servo is not None:
            horizontal.append([getattr(servo, f"servo{i}_raw") for i in range(1, 5)])
    assert horizontal and all(pwm == [1500, 1500, 1500, 1500] for pwm in horizontal)
    # The owner's own stick does move them: the check above can fail.
    owner.mav.manual_control_send(1, 1000, 0, 500, 0, 0)
    forward = _recv(
        owner,
        "SERVO_OUTPUT_RAW",
        condition=lambda s: (
            [s.servo1_raw, s.servo2_raw, s.servo3_raw, s.servo4_raw] != [1500, 1500, 1500, 1500]
        ),
    )
    assert forward is not None


def test_replayed_signed_frames_are_refused_on_the_same_and_on_another_link(served):
    server, connect = served
    key = os.urandom(32)
    _provision(connect(), key)
    owner = connect(key)
    _arm(owner)
    disarm = owner.mav.command_long_encode(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)
    recorded = disarm.pack(owner.mav)  # signed, with the owner's next timestamp
    owner.write(recorded)
    assert _wait(lambda: not server.simulator.autopilot.armed)
    _arm(owner)
    replays = _rejected(server, "replay")
    owner.write(recorded)  # the same bytes again on the same link
    with socket.create_connection(("127.0.0.1", server.port), timeout=5) as raw:
        raw.sendall(recorded)  # and from another connection (the streams table is shared)
        assert _wait(lambda: _rejected(server, "replay") >= replays + 2)
    assert server.simulator.autopilot.armed


def test_the_key_changes_only_from_a_signed_link_and_never_while_armed(served):
    server, connect = served
    key, other = os.urandom(32), os.urandom(32)
    _provision(connect(), key)
    # An unsigned SETUP_SIGNING with another key is dropped like any unsigned frame.
    foreign = connect()
    before = _rejected(server, "unsigned")
    signing.send_setup_signing(foreign, other, 1)
    assert _wait(lambda: _rejected(server, "unsigned") > before)
    assert server.endpoint.signing.key == key
    # Unsigned RADIO_STATUS is let through, as ArduPilot's accept list does.
    accepted = server.endpoint.signing.accepted["unsigned"]
    foreign.mav.radio_status_send(200, 180, 100, 10, 5, 0, 0)
    assert _wait(lambda: server.endpoint.signing.accepted["unsigned"] > accepted)

    owner = connect(key)
    _arm(owner)
    signing.send_setup_signing(owner, other, 1)
    text = _recv(owner, "STATUSTEXT", condition=lambda t: "signing" in t.text)
    assert text is not None and text.text == signing.ARMED_REFUSAL
    assert server.endpoint.signing.key == key

    owner.mav.command_long_send(1, 1, 400, 0, 0, 0, 0, 0, 0, 0, 0)
    assert _wait(lambda: not server.simulator.autopilot.armed)
    signing.send_setup_signing(owner, bytes(32), 1)  # signed, disarmed, all zero: off
    assert _wait(lambda: not server.endpoint.signing.active)
    plain = connect()
    assert _recv(plain, "HEARTBEAT", condition=lambda m: not _is_signed(m)) is not None
    _arm(plain)  # unsigned commands work again once signing is off


@pytest.mark.slow
def test_the_controller_with_the_key_drives_the_vehicle_a_foreign_client_cannot(served, tmp_path):
    zenoh = pytest.importorskip("zenoh")
    from manta import msgs
    from manta.keys import Keys
    from services.controller import Controller, ControllerConfig
    from services.session import Service, ZenohProfile

    server, connect = served
    key = os.urandom(32)
    key_file = _write_key(tmp_path, key.hex().encode())
    # The vehicle already holds the key (ArduPilot keeps it in its storage).
    server.endpoint.signing.load(key, signing.timestamp_now())
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        hub_endpoint = f"tcp/127.0.0.1:{probe.getsockname()[1]}"
    hub = zenoh.open(ZenohProfile.hub(hub_endpoint).to_config())
    keys = Keys("signed1")
    profile = ZenohProfile(connect=(hub_endpoint,))
    states = []
    try:
        with Service("controller", profile, keys) as svc, Service("op", profile, keys) as op:
            config = ControllerConfig(
                mavlink=f"tcp:127.0.0.1:{server.port}", mavlink_key=str(key_file)
            )
            controller = Controller(svc, config)
            loop = threading.Thread(target=svc.spin, args=(controller.tick, 0.02))
            loop.start()
            try:
                op.subscribe(keys.vehicle_state, msgs.VehicleState, lambda k, m: states.append(m))
                assert _wait(lambda: len(states) > 5, timeout=15.0)
                armed = False
                deadline = time.monotonic() + 20.0
                while not armed and time.monotonic() < deadline:
                    for action, mode in ((msgs.VehicleRequest.SET_MODE, "STABILIZE"),
                                         (msgs.VehicleRequest.ARM, "")):  # fmt: skip
                        payload, encoding = msgs.encode(
                            msgs.VehicleRequest(action=action, mode=mode)
                        )
                        list(op.session.get(keys.vehicle_request, payload=payload,
                                            encoding=encoding, timeout=6.0))  # fmt: skip
                    armed = _wait(lambda: server.simulator.autopilot.armed, timeout=1.0)
                assert armed, "the signed controller could not arm the vehicle"
                plan = msgs.Plan(plan_id=1)
                for t, x in ((0.0, 0.0), (3.0, 0.5), (6.0, 1.0)):
                    plan.points.add(t=t, position=msgs.Vector3(x=x, z=states[-1].position.z))
                op.publisher(keys.plan_active, msgs.Plan).put(plan)
                foreign = connect()
                before = _rejected(server, "unsigned")
                for _ in range(5):
                    foreign.mav.command_long_send(1, 1, 400, 0, 0, FORCE_DISARM, 0, 0, 0, 0, 0)
                    time.sleep(0.05)
                assert _wait(lambda: _rejected(server, "unsigned") >= before + 5)
                assert server.simulator.autopilot.armed
                assert _wait(lambda: states[-1].position.x > 0.3, timeout=20.0)
            finally:
                svc.stop_event.set()
                loop.join(timeout=5.0)
                controller.close()
    finally:
        hub.close()
    assert server.endpoint.signing.accepted["ok"] > 100  # its commands were signed ones


@pytest.mark.slow
def test_keygen_and_setup_provision_the_vehicle_from_the_command_line(served, tmp_path, capsys):
    server, connect = served
    key_file = tmp_path / "mavlink.key"
    assert signing.main(["keygen", str(key_file)]) == 0
    assert key_file.stat().st_mode & 0o777 == 0o600 and len(key_file.read_bytes()) == 32
    assert signing.main(["keygen", str(key_file)]) == 2  # never overwrites a key
    url = f"tcp:127.0.0.1:{server.port}"
    assert signing.main(["setup", "--mavlink", url, "--key", str(key_file)]) == 0
    assert "signs with the new key" in capsys.readouterr().out
    assert server.endpoint.signing.key == key_file.read_bytes()
    # Changing it needs the current key: an unsigned request is dropped, so no proof comes.
    other = tmp_path / "other.key"
    assert signing.main(["keygen", str(other)]) == 0
    args = ["setup", "--mavlink", url, "--key", str(other), "--timeout", "2"]
    assert signing.main(args) == 1
    assert server.endpoint.signing.key == key_file.read_bytes()
    assert signing.main([*args, "--current-key", str(key_file)]) == 0
    assert server.endpoint.signing.key == other.read_bytes()


def test_two_signed_programs_on_one_sysid_do_not_lock_each_other_out(served):
    # The controller and `manta send` both speak as 255/190: separate link ids and
    # wall-clock timestamps keep their streams apart (pymavlink alone gives both link 0
    # and timestamps that advance 10 us per frame, so the later one would win forever).
    server, connect = served
    key = os.urandom(32)
    _provision(connect(), key)
    first = connect(key)
    time.sleep(0.2)
    second = connect(key)
    assert first.mav.signing.link_id != second.mav.signing.link_id
    for client in (first, second, first, second):
        _gcs_beat(client)
        client.mav.command_long_send(
            1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, 148, 0, 0, 0, 0, 0, 0
        )
        ack = _recv(client, "COMMAND_ACK", condition=lambda a: a.command == 512)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert _rejected(server, "replay") == 0 and _rejected(server, "old_timestamp") == 0


@pytest.mark.slow
def test_manta_send_with_the_key_reads_signed_telemetry_and_refuses_a_loose_key(
    served, tmp_path, capsys
):
    import numpy as np

    from manta.cli import send
    from manta.model import frames

    server, connect = served
    key = os.urandom(32)
    server.endpoint.signing.load(key, signing.timestamp_now())
    key_file = _write_key(tmp_path, key)
    watcher = connect(key)
    here = _recv(watcher, "LOCAL_POSITION_NED", timeout=10.0)
    assert here is not None, "no signed LOCAL_POSITION_NED"
    x, y, z = frames.ned_to_world(np.array([here.x, here.y, here.z]))
    url = f"tcp:127.0.0.1:{server.port}"
    argv = [f"{x:.3f}", f"{y:.3f}", f"{z:.3f}", "--mavlink", url, "--mavlink-key", str(key_file)]
    assert send.main([*argv, "--tolerance", "0.5", "--timeout", "20"]) == 0
    assert "arrived" in capsys.readouterr().out
    assert server.endpoint.signing.accepted["ok"] > 0
    key_file.chmod(0o640)
    with pytest.raises(ValueError, match="chmod 600"):
        send.main([*argv, "--timeout", "5"])
    with pytest.raises(ValueError, match="give --mavlink"):
        send.main(["0", "0", "0", "--mavlink-key", str(key_file)])

"""Helpers of ``manta bench faults`` (issue 17): the link-cut relay, the profile copy's
MAVLink routing, the re-arm count and the longest gap."""

from __future__ import annotations

import socket
import time

import pytest

from manta.bench.faults import (
    Relay,
    automatic_rearms,
    longest_gap,
    profile_copy,
    route_controller_mavlink,
    simulator_port,
)


def test_an_arm_after_a_disarm_counts_only_without_an_arm_request_since():
    armed = [(0.0, True), (1.0, False), (2.0, True), (3.0, False), (5.0, True)]
    assert automatic_rearms(armed, arm_requests=[4.0]) == [2.0]
    assert automatic_rearms(armed, arm_requests=[1.5, 4.0]) == []
    # Starting disarmed: the first arm needs a request too.
    assert automatic_rearms([(0.0, False), (1.0, True)], []) == [1.0]
    assert automatic_rearms([(0.0, False), (1.0, True)], [0.5]) == []
    # A request before the disarm does not cover an arm after it.
    assert automatic_rearms([(0.0, True), (2.0, False), (3.0, True)], [1.0]) == [3.0]


def test_longest_gap_includes_the_window_ends():
    assert longest_gap([1.0, 2.0, 2.5], 0.0, 6.0) == pytest.approx(3.5)
    assert longest_gap([], 1.0, 4.0) == pytest.approx(3.0)
    assert longest_gap([-5.0, 0.5, 9.0], 0.0, 1.0) == pytest.approx(0.5)


def test_the_profile_copy_routes_only_the_controller_through_the_relay(tmp_path):
    path, vehicle, hub = profile_copy("sim", tmp_path, 3.0, mavlink_via=4321)
    text = path.read_text()
    assert '"--mavlink", "tcp:127.0.0.1:4321"' in text
    sim = simulator_port(path)
    assert sim not in (4321, 5760)
    assert f'ready = "tcp:127.0.0.1:{sim}"' in text
    with pytest.raises(ValueError, match="exactly one"):
        route_controller_mavlink("no mavlink here", 1)


def _echo_server():
    server = socket.create_server(("127.0.0.1", 0))

    def serve():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            conn.sendall(b"hello")

    import threading

    threading.Thread(target=serve, daemon=True).start()
    return server


def test_the_relay_relays_cuts_and_restores():
    server = _echo_server()
    relay = Relay(server.getsockname()[1])
    try:
        first = socket.create_connection(("127.0.0.1", relay.port), timeout=2)
        assert first.recv(5) == b"hello"
        relay.cut()
        first.settimeout(2)
        assert first.recv(5) == b""  # the relayed connection is closed
        refused = socket.create_connection(("127.0.0.1", relay.port), timeout=2)
        refused.settimeout(2)
        assert refused.recv(5) == b""  # new ones are closed at once while cut
        relay.restore()
        deadline = time.monotonic() + 2
        again = socket.create_connection(("127.0.0.1", relay.port), timeout=2)
        again.settimeout(2)
        assert again.recv(5) == b"hello" and time.monotonic() < deadline
        assert relay.accepted == 2 and relay.refused == 1
        for sock in (first, refused, again):
            sock.close()
    finally:
        relay.close()
        server.close()

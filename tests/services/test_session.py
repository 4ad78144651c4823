"""Service sessions over real Zenoh: typed pub/sub, tokens, heartbeats, dropped bad payloads."""

from __future__ import annotations

import threading

import pytest

from manta import msgs
from manta.keys import Keys
from services.session import Service, ZenohProfile


def test_typed_message_round_trips_between_two_services(hub, peer_profile, wait_until):
    keys = Keys("t1")
    received = []
    with Service("alpha", peer_profile, keys) as alpha, Service("beta", peer_profile, keys) as beta:
        beta.subscribe(keys.vehicle_state, msgs.VehicleState, lambda k, m: received.append((k, m)))
        publisher = alpha.publisher(keys.vehicle_state, msgs.VehicleState)
        sent = msgs.VehicleState(mode="STABILIZE", armed=True, position=msgs.Vector3(x=1.5))

        def delivered():
            publisher.put(sent)
            return bool(received)

        assert wait_until(delivered, timeout_s=5.0, period_s=0.1)
    key, message = received[0]
    assert key == "manta/t1/vehicle/state"
    assert message == sent


def test_malformed_payload_is_logged_and_dropped_and_service_keeps_going(
    hub, peer_profile, wait_until
):
    keys = Keys("t2")
    good, logs = [], []
    with Service("victim", peer_profile, keys) as victim, Service("eve", peer_profile, keys) as eve:
        victim.subscribe(keys.plan_active, msgs.Plan, lambda k, m: good.append(m))
        eve.subscribe(keys.log("victim"), msgs.Log, lambda k, m: logs.append(m.message))
        raw = eve.session.declare_publisher(keys.plan_active)
        assert wait_until(lambda: raw.matching_status.matching, timeout_s=5.0)
        raw.put(b"\x0a\xff\xff garbage", encoding=msgs.encoding_for(msgs.Plan))
        raw.put(b"{}", encoding="application/json")
        payload, encoding = msgs.encode(msgs.Plan(plan_id=42))
        raw.put(payload, encoding=encoding)
        assert wait_until(lambda: good and victim.dropped.total() == 2, timeout_s=5.0)
        assert wait_until(lambda: len(logs) >= 2, timeout_s=5.0)
        raw.undeclare()
    assert good[0].plan_id == 42
    assert victim.dropped.by_key == {"manta/t2/plan/active": 2}
    assert any("malformed message on manta/t2/plan/active" in text for text in logs)


def test_liveliness_token_appears_while_open_and_vanishes_on_close(hub, peer_profile, wait_until):
    keys = Keys("t3")
    events = []
    watcher = hub.liveliness().declare_subscriber(
        keys.alive(), lambda s: events.append((str(s.kind), str(s.key_expr))), history=True
    )
    try:
        service = Service("ephemeral", peer_profile, keys).open()
        assert wait_until(lambda: any("PUT" in kind for kind, _ in events), timeout_s=5.0)
        service.close()
        assert wait_until(lambda: any("DELETE" in kind for kind, _ in events), timeout_s=5.0)
    finally:
        watcher.undeclare()
    assert {key for _, key in events} == {"manta/t3/alive/ephemeral"}


def test_spin_beats_heartbeat_and_stops_on_stop_event(hub, peer_profile, wait_until):
    keys = Keys("t4")
    beats, steps = [], []
    with Service("ticker", peer_profile, keys) as ticker, Service("ear", peer_profile, keys) as ear:
        ear.subscribe(keys.heartbeat("ticker"), msgs.Heartbeat, lambda k, m: beats.append(m))
        thread = threading.Thread(target=ticker.spin, args=(lambda: steps.append(1), 0.02))
        thread.start()
        try:
            assert wait_until(lambda: len(beats) >= 3, timeout_s=5.0)
        finally:
            ticker.stop_event.set()
            thread.join(timeout=5.0)
        assert not thread.is_alive()
    assert {b.service for b in beats} == {"ticker"}
    assert [b.count for b in beats] == sorted(b.count for b in beats)
    assert len(steps) > 10


def test_profile_rejects_bad_mode_and_endpoint():
    with pytest.raises(ValueError, match="zenoh mode must be one of"):
        ZenohProfile(mode="broker")
    with pytest.raises(ValueError, match="tcp/HOST:PORT"):
        ZenohProfile(connect=("localhost",))


def test_keys_reject_a_vehicle_name_with_wildcards():
    with pytest.raises(ValueError, match="vehicle must be a non-empty name"):
        Keys("bad/*")
    assert Keys("rov1").vehicle_state == "manta/rov1/vehicle/state"


def test_rejections_are_logged_once_per_reason_and_counted():
    """Defect 6: a flood of one reason hid a rarer one (per-key rate limit), while
    identical lines repeated elsewhere."""
    from services.session import RejectionLog

    lines = []
    rejections = RejectionLog(lambda level, text: lines.append(text), summary_period_s=3600.0)
    for k in range(500):
        rejections.add(f"speed {k}e-9 must be in [0.01, 1] m/s")
    rejections.add("plan 7: point 3 is NaN")
    for _ in range(30):
        rejections.add("plan 7: point 3 is NaN")
    assert lines == [
        "rejected: speed 0e-9 must be in [0.01, 1] m/s (first of this reason)",
        "rejected: plan 7: point 3 is NaN (first of this reason)",
    ]
    assert sorted(rejections.counts.values()) == [31, 500] and rejections.total() == 531


def test_a_repeated_reason_gets_a_summary_line_with_its_count():
    from services.session import RejectionLog

    lines = []
    rejections = RejectionLog(lambda level, text: lines.append(text), summary_period_s=0.0)
    rejections.add("bad thing 1")
    rejections.add("bad thing 2")
    assert lines[-1] == "rejected 2 times (1 since the last line): bad thing 2"
    many = RejectionLog(lambda level, text: lines.append(text), max_reasons=3)
    for k in range(100):
        many.add(f"reason {'abcdefghij'[k % 10]}")
    assert len(many.counts) == 4 and many.counts["other"] == 70  # bounded under a flood

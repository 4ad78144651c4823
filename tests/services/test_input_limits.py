"""Bounded, validated input at the planner, a real process over real Zenoh (issue 17, defects
5, 6 and 7): an empty request, inverted map bounds, a speed that asked for 559 GiB, map
updates past the size caps; each rejection logged once per reason; plan ids that never
repeat across a restart."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

import pytest

from manta import msgs
from manta.keys import Keys
from services.planner import MAX_MAP_BYTES, MAX_PRIMITIVES, validate_request
from services.session import Service


def start_planner(vehicle: str, hub_endpoint: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "services.planner", "--vehicle", vehicle]
        + ["--zenoh-connect", hub_endpoint],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def ask(service: Service, key: str, request: msgs.PlanRequest, timeout_s: float = 10.0):
    payload, encoding = msgs.encode(request)
    replies = list(service.session.get(key, payload=payload, encoding=encoding, timeout=timeout_s))
    assert len(replies) == 1 and replies[0].ok is not None
    return msgs.decode(replies[0].ok.payload.to_bytes(), str(replies[0].ok.encoding))


def wait_for_planner(operator: Service, keys: Keys, wait_until) -> None:
    assert wait_until(
        lambda: list(operator.session.liveliness().get(keys.alive("planner"), timeout=1.0)),
        timeout_s=30.0,
        period_s=0.2,
    )


START = msgs.Vector3(x=0.0, y=0.0, z=-2.0)
GOAL = msgs.Vector3(x=2.0, y=1.0, z=-2.0)


def a_map(primitives: int, lo=(-5.0, -5.0, -8.0), hi=(10.0, 8.0, 0.0)) -> msgs.Map:
    world = msgs.Map(
        version=99,
        bounds_min=msgs.Vector3(x=lo[0], y=lo[1], z=lo[2]),
        bounds_max=msgs.Vector3(x=hi[0], y=hi[1], z=hi[2]),
    )
    for i in range(primitives):
        world.primitives.add(
            kind=msgs.Primitive.SPHERE,
            name=f"s{i}",
            center=msgs.Vector3(x=8.0, y=6.0, z=-7.0),
            radius=0.1,
        )
    return world


@pytest.mark.slow
def test_bad_requests_and_oversize_map_updates_are_refused_once_per_reason(
    hub, hub_endpoint, peer_profile, wait_until
):
    keys = Keys("lim1")
    process = start_planner(keys.vehicle, hub_endpoint)
    try:
        with Service("operator", peer_profile, keys) as operator:
            plans = []
            operator.subscribe(keys.plan_active, msgs.Plan, lambda k, m: plans.append(m))
            wait_for_planner(operator, keys, wait_until)

            # Defect 5: an empty request planned to the surface and made it active.
            for _ in range(20):
                empty = ask(operator, keys.plan_request, msgs.PlanRequest())
                assert not empty.ok and "start must be set" in empty.error
            no_goal = ask(operator, keys.plan_request, msgs.PlanRequest(start=START))
            assert not no_goal.ok and "target" in no_goal.error and "tool_target" in no_goal.error

            # Inverted bounds in a request were silently ignored (the planner's own map used).
            inverted = msgs.PlanRequest(start=START, target=GOAL)
            inverted.map.CopyFrom(a_map(0, lo=(10.0, 8.0, 0.0), hi=(-5.0, -5.0, -8.0)))
            reply = ask(operator, keys.plan_request, inverted)
            assert not reply.ok and "map.bounds_min" in reply.error

            # speed = 1e-9 answered with a MemoryError of 559 GiB: now the allowed range.
            for k in range(1, 11):
                slow = ask(
                    operator,
                    keys.plan_request,
                    msgs.PlanRequest(start=START, target=GOAL, speed=k * 1e-9),
                )
                assert not slow.ok and "speed must be 0 (the default) or in [0.01, 1.0] m/s" in (
                    slow.error
                )

            # A map update over the byte cap (a 1e6-primitive update was 50 MB and never
            # finished) and one over the primitive cap are both dropped.
            raw = operator.session.declare_publisher(keys.map_update)
            assert wait_until(lambda: raw.matching_status.matching, timeout_s=5.0)
            huge = msgs.MapUpdate(map=a_map(100_000))
            payload, encoding = msgs.encode(huge)
            assert len(payload) > MAX_MAP_BYTES
            raw.put(payload, encoding=encoding)
            many = msgs.MapUpdate(map=a_map(MAX_PRIMITIVES + 1))
            payload, encoding = msgs.encode(many)
            assert len(payload) <= MAX_MAP_BYTES
            raw.put(payload, encoding=encoding)
            raw.undeclare()

            # It keeps serving, on its own map (the floods did not replace it).
            good = ask(operator, keys.plan_request, msgs.PlanRequest(start=START, target=GOAL))
            assert good.ok, good.error
            assert good.plan.map_version != 99
            assert wait_until(lambda: plans and plans[-1].plan_id == good.plan.plan_id, 5.0)
            assert [p.plan_id for p in plans] == [good.plan.plan_id] * len(plans)
    finally:
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=30)
    text = err.decode()
    assert process.returncode == 0, text[-2000:]
    # Defect 6: each distinct reason once (20 empty requests, 10 speeds), none lost.
    assert text.count("rejected: bad request on manta/lim1/plan/request: start must be set") == 1
    assert text.count("speed must be 0 (the default)") == 1
    assert text.count("map.bounds_min") == 1
    assert f"exceeds the limit of {MAX_MAP_BYTES} bytes" in text
    assert f"holds {MAX_PRIMITIVES + 1} primitives; the limit is {MAX_PRIMITIVES}" in text


def test_every_request_field_is_range_checked_naming_the_field():
    def refused(request: msgs.PlanRequest) -> str:
        with pytest.raises(ValueError) as info:
            validate_request(request)
        return str(info.value)

    assert "start must be set" in refused(msgs.PlanRequest())
    assert "start_yaw" in refused(msgs.PlanRequest(start=START, target=GOAL, start_yaw=1e9))
    assert "target_yaw" in refused(
        msgs.PlanRequest(start=START, target=GOAL, target_yaw=float("nan"))
    )
    assert "target must be finite and in [-10000, 10000] m" in refused(
        msgs.PlanRequest(start=START, target=msgs.Vector3(x=float("inf")))
    )
    assert "speed" in refused(msgs.PlanRequest(start=START, target=GOAL, speed=-0.3))
    assert "speed" in refused(msgs.PlanRequest(start=START, target=GOAL, speed=float("nan")))
    joints = msgs.PlanRequest(start=START, target=GOAL)
    joints.start_joint_positions.extend([0.0] * 7)
    assert "start_joint_positions must hold 0 or 5 values" in refused(joints)
    joints = msgs.PlanRequest(start=START, target=GOAL)
    joints.start_joint_positions.extend([0.0, 0.0, 1e6, 0.0, 0.0])
    assert "start_joint_positions must be finite and in" in refused(joints)
    big = msgs.PlanRequest(start=START, target=GOAL)
    big.map.CopyFrom(a_map(MAX_PRIMITIVES + 1))
    assert f"the limit is {MAX_PRIMITIVES}" in refused(big)
    far = msgs.PlanRequest(start=START, target=GOAL)
    far.map.CopyFrom(a_map(0, lo=(-1e6, -5.0, -8.0)))
    assert "map.bounds_min must be finite and in [-10000, 10000] m" in refused(far)
    validate_request(msgs.PlanRequest(start=START, target=GOAL, speed=0.3))  # a good one passes


def test_plan_ids_never_repeat_across_a_planner_restart(
    hub, hub_endpoint, peer_profile, wait_until
):
    """Defect 7: ids restarted at 1 and the controller ignored the new plan 1."""
    keys = Keys("lim2")
    ids = []
    with Service("operator", peer_profile, keys) as operator:
        for _ in range(2):
            process = start_planner(keys.vehicle, hub_endpoint)
            try:
                wait_for_planner(operator, keys, wait_until)
                for _ in range(2):
                    reply = ask(
                        operator, keys.plan_request, msgs.PlanRequest(start=START, target=GOAL)
                    )
                    assert reply.ok, reply.error
                    ids.append(reply.plan.plan_id)
            finally:
                process.kill()  # a crash: nothing saved on the way out
                process.wait(timeout=10)
            # Its token must be gone before the next one is looked for.
            assert wait_until(
                lambda: (
                    not list(operator.session.liveliness().get(keys.alive("planner"), timeout=0.5))
                ),
                timeout_s=15.0,
            )
            time.sleep(0.01)
    assert len(set(ids)) == 4
    assert ids == sorted(ids)
    assert all(i < 2**53 for i in ids)  # exact as a float too (JSON, plots)

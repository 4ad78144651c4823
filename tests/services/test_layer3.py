"""Layer 3 live in the planner process, over real Zenoh sessions: a map update that closes
the active tunnel is decided on, the vehicle holds (a plan of its own), and the certified
branch repair becomes the active plan under a new id."""

from __future__ import annotations

import math

import numpy as np
import pytest

from manta import msgs
from manta import msgs_convert as convert
from manta.bench.queries import benchmark_queries, build_environment
from manta.keys import Keys
from manta.world.map import MapUpdate
from manta.world.primitives import Box, Sphere
from services.controller import reference_of_plan
from services.planner import PlannerConfig, PlannerService
from services.session import Service
from tests.services.test_planner import ask

pytestmark = pytest.mark.slow


def _state(pose, arm) -> msgs.VehicleState:
    state = msgs.VehicleState(position=convert.vec3(pose[:3]), position_valid=True)
    half = 0.5 * float(pose[3])
    state.orientation.CopyFrom(msgs.Quaternion(w=math.cos(half), z=math.sin(half)))
    state.joints_valid = True
    state.joint_positions.extend(np.asarray(arm, float).tolist())
    return state


def _update(world_map, update) -> tuple:
    new_map, zone = world_map.apply(update)
    message = msgs.MapUpdate(map=convert.map_to_msg(new_map))
    message.changed_min.CopyFrom(convert.vec3(zone.lo))
    message.changed_max.CopyFrom(convert.vec3(zone.hi))
    return new_map, message


def test_a_closed_tunnel_is_held_then_repaired_live_with_new_plan_ids(
    hub, peer_profile, wait_until
):
    query = next(q for q in benchmark_queries() if q.id == "E2-nu1.4-03")
    env = build_environment("two_tunnels", 1.4)
    keys = Keys("layer3")
    with (
        Service("planner", peer_profile, keys) as planner_service,
        Service("operator", peer_profile, keys) as operator,
    ):
        PlannerService(planner_service, PlannerConfig(), env.map)
        plans, decisions = [], []
        operator.subscribe(keys.plan_active, msgs.Plan, lambda k, m: plans.append(m))
        operator.subscribe(
            keys.monitor_decision, msgs.MonitorDecision, lambda k, m: decisions.append(m)
        )
        state_pub = operator.publisher(keys.vehicle_state, msgs.VehicleState)
        map_pub = operator.publisher(keys.map_update, msgs.MapUpdate)

        request = msgs.PlanRequest(start=convert.vec3(query.start[:3]), start_yaw=query.start[3])
        request.tool_target.position.CopyFrom(convert.vec3(query.target_position))
        reply = ask(operator, keys.plan_request, request, timeout_s=60.0)
        assert reply.ok, reply.error
        nominal = reply.plan
        _, poses = convert.plan_arrays(nominal)
        arm = convert.plan_joint_positions(nominal)
        assert poses[np.abs(poses[:, 0] - 6.0) < 0.4, 1].max() < -0.9  # the lower tunnel

        k = int(0.4 * (len(poses) - 1))
        for _ in range(10):  # the vehicle, 40 % along
            state_pub.put(_state(poses[k], arm[k]))

        # far from the route: retained, nothing else published
        world, far = _update(env.map, MapUpdate(add=(Sphere("far", (1.0, 2.5, 0.5), 0.2),)))
        map_pub.put(far)
        assert wait_until(lambda: len(decisions) >= 1, 30.0)
        assert decisions[0].decision == msgs.MonitorDecision.RETAINED_NO_INTERSECTION
        assert decisions[0].plan_id == nominal.plan_id and decisions[0].map_version == 1

        # the lower tunnel closes ahead of the vehicle
        closed = Box("debris", (6.0, -1.35, 2.0), (0.5, 1.1, 4.0))
        _, close = _update(world, MapUpdate(add=(closed,)))
        map_pub.put(close)
        assert wait_until(lambda: len(decisions) >= 2, 60.0)
        decision = decisions[1]
        assert decision.decision == msgs.MonitorDecision.REPAIRED_BRANCH, decision.reason
        assert decision.map_version == 2 and len(decision.invalid_edges) > 0
        assert wait_until(lambda: any(p.plan_id == decision.repaired_plan_id for p in plans), 10.0)
        ids = [p.plan_id for p in plans]
        hold = next(p for p in plans if p.planner == "manta-hold")
        repaired = next(p for p in plans if p.plan_id == decision.repaired_plan_id)
        # the hold comes first, both ids new, each greater than the last
        assert nominal.plan_id < hold.plan_id < repaired.plan_id
        assert ids.index(hold.plan_id) < ids.index(repaired.plan_id)
        hold_times, hold_poses = convert.plan_arrays(hold)
        assert len(hold_times) >= 2 and np.all(np.diff(hold_times) > 0)
        assert reference_of_plan(hold).pose.shape[0] >= 2  # the controller can track it
        assert np.ptp(hold_poses[:, :3], axis=0).max() == 0.0  # station keeping at r_bar
        np.testing.assert_allclose(hold_poses[0, :3], convert.array3(decision.hold_position))
        assert repaired.map_version == 2 and repaired.metrics.certified
        _, rep = convert.plan_arrays(repaired)
        onward = rep[int(np.argmin(rep[:, 0])) :]
        in_tunnels = onward[(onward[:, 0] > 4.3) & (onward[:, 0] < 6.4)]
        assert len(in_tunnels) and in_tunnels[:, 1].min() > 0.9  # through the upper tunnel

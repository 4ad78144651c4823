"""Layer 3 on real maps with the real planner: each decision of Algorithm 2 from a real
scenario on E2 (two tunnels, nu = 1.4), the primary route through the lower tunnel."""

from __future__ import annotations

import copy

import numpy as np
import pytest

from manta.bench.queries import benchmark_queries, build_environment
from manta.monitor.graph_status import update_edge_status
from manta.monitor.monitor import Decision, ExecutionMonitor, MonitorInputError
from manta.monitor.params import MonitorParams
from manta.monitor.route_repair import forward_progress
from manta.plan.certification import TrajectoryCertifier
from manta.plan.lattice import ReducedClearance
from manta.plan.planner import Planner
from manta.plan.route_graph import EdgeStatus
from manta.world.distance_field import DistanceField
from manta.world.map import MapUpdate, RiskRegion
from manta.world.primitives import Box, Sphere

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def e2():
    query = next(q for q in benchmark_queries() if q.id == "E2-nu1.4-03")
    env = build_environment("two_tunnels", 1.4)
    planner = Planner()
    plan = planner.plan(env.map, np.array(query.start), np.array(query.w_T_g))
    assert plan.ok
    # the scenarios below assume the nominal route takes the lower (-y) tunnel
    assert plan.base[np.abs(plan.base[:, 0] - 6.0) < 0.4, 1].max() < -0.9
    return env, query, planner, plan


def _monitor(e2, fraction=0.4, params=None):
    env, query, planner, plan = e2
    monitor = ExecutionMonitor(planner, params)
    monitor.start(plan, env.map, np.array(query.w_T_g))
    k = int(fraction * (len(plan.base) - 1))
    monitor.advance(plan.base[k])
    return monitor, plan.base[k], plan.arm[k]


LOWER_CLOSED = Box("debris_lower", (6.0, -1.35, 2.0), (0.5, 1.1, 4.0))
UPPER_CLOSED = Box("debris_upper", (4.7, 1.35, 2.0), (0.5, 1.1, 4.0))


def test_an_update_far_from_the_suffix_is_retained_without_evaluating_it(e2):
    monitor, base, arm = _monitor(e2)
    decision = monitor.on_map_update(
        MapUpdate(add=(Sphere("far", (1.0, 2.5, 0.5), 0.2),)), base, arm
    )
    assert decision.decision is Decision.RETAINED_NO_INTERSECTION
    assert monitor.suffix_evaluations == 0 and decision.checked == 0 and decision.chi is None
    assert monitor.plan is e2[3] and decision.map_version == 1


def test_an_update_behind_the_vehicle_is_retained_without_evaluating_it(e2):
    monitor, base, arm = _monitor(e2, 0.6)
    # on the traversed prefix, right where the vehicle passed
    behind = Sphere("behind", e2[3].base[3, :3], 0.2)
    decision = monitor.on_map_update(MapUpdate(add=(behind,)), base, arm)
    assert decision.decision is Decision.RETAINED_NO_INTERSECTION
    assert monitor.suffix_evaluations == 0


def _touching_sphere(monitor, field, rng):
    """A small sphere 0.06-0.12 m off the suffix's spheres: inside the padded envelope, but
    leaving chi >= delta_exec."""
    uvms = monitor.uvms
    centres = uvms.sphere_centres(monitor.plan.q[monitor.k_c :])
    radii = uvms.sphere_radii
    r_obs = 0.05
    flat_c, flat_r = centres.reshape(-1, 3), np.tile(radii, len(centres))
    for _ in range(4000):
        j = rng.integers(len(flat_c))
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        p = flat_c[j] + d * (flat_r[j] + r_obs + 0.09)
        gap = np.min(np.linalg.norm(flat_c - p, axis=1) - flat_r) - r_obs
        if 0.07 <= gap <= 0.12 and field.map.signed_distance(p[None])[0] > r_obs + 0.3:
            return Sphere("touch", p, r_obs)
    raise AssertionError("no touching placement found")


def test_an_update_touching_the_envelope_is_rechecked_and_retained_when_chi_holds(e2):
    monitor, base, arm = _monitor(e2, 0.5)
    field = DistanceField.build(e2[0].map)
    sphere = _touching_sphere(monitor, field, np.random.default_rng(3))
    decision = monitor.on_map_update(MapUpdate(add=(sphere,)), base, arm)
    assert decision.decision is Decision.RETAINED_SUFFIX_CLEAR
    assert decision.chi >= MonitorParams().delta_exec and decision.checked > 0
    assert monitor.suffix_evaluations == 1


def test_debris_on_the_suffix_with_a_way_around_is_repaired_directly(e2):
    monitor, base, arm = _monitor(e2)
    decision = monitor.on_map_update(
        MapUpdate(add=(Sphere("rock", (8.6, -1.2, 2.4), 0.25),)), base, arm
    )
    assert decision.decision is Decision.REPAIRED_DIRECT, decision.reason
    assert decision.chi < MonitorParams().delta_exec
    plan = decision.plan
    assert plan.ok and plan.task_success and plan.map_version == 1
    np.testing.assert_allclose(plan.base[0], decision.hold.base, atol=1e-9)
    # certified on the new map, independently of the planner's own certificate
    new_map = monitor.map
    certifier = TrajectoryCertifier(monitor.uvms, new_map, DistanceField.build(new_map))
    assert certifier.certify(plan.q).ok
    assert monitor.plan is plan and monitor.k_c == 0


def test_a_closed_tunnel_is_repaired_through_the_other_tunnel_by_a_branch(e2):
    monitor, base, arm = _monitor(e2)
    decision = monitor.on_map_update(MapUpdate(add=(LOWER_CLOSED,)), base, arm)
    assert decision.decision is Decision.REPAIRED_BRANCH, decision.reason
    # the direct route goes back round the rock: the forward filter rejects it
    assert any(r.kind == "direct" and "backward" in r.reason for r in decision.rejected)
    plan = decision.plan
    assert plan.ok and plan.task_success
    # it backs out of the lower tunnel, round the rock's head, then through the upper one
    onward = plan.base[int(np.argmin(plan.base[:, 0])) :]
    assert onward[0, 0] < 3.0
    in_tunnels = onward[(onward[:, 0] > 4.3) & (onward[:, 0] < 6.4)]
    assert len(in_tunnels) and in_tunnels[:, 1].min() > 0.9  # the upper (+y) tunnel
    assert decision.edges.invalid  # the lower tunnel's edges


def test_edge_statuses_after_an_update_equal_a_full_re_evaluation(e2):
    monitor, base, arm = _monitor(e2)
    before = copy.deepcopy(monitor.graph)
    decision = monitor.on_map_update(MapUpdate(add=(LOWER_CLOSED,)), base, arm)
    assert 0 < len(decision.edges.evaluated) < len(before.edges)  # only edges near Z
    p = MonitorParams()
    update_edge_status(
        before, monitor.clearance.body, monitor.field, None, p.delta_g, p.sigma_g, p.rho_z, 1
    )
    assert [e.status for e in monitor.graph.edges] == [e.status for e in before.edges]
    assert any(e.status is EdgeStatus.INVALID for e in before.edges)


def test_a_closed_world_ends_in_a_safe_hold_naming_the_invalid_edges(e2):
    monitor, base, arm = _monitor(e2)
    decision = monitor.on_map_update(MapUpdate(add=(LOWER_CLOSED, UPPER_CLOSED)), base, arm)
    assert decision.decision is Decision.SAFE_HOLD
    assert decision.plan is None and monitor.plan is None
    report = decision.report()
    assert report["invalid_edges"] and set(report["invalid_edges"]) == set(decision.invalid_edges)
    graph = monitor.graph
    # every corridor of the family crosses a closed bottleneck
    for c in {e.corridor for e in graph.edges}:
        assert any(graph.edges[i].corridor == c for i in decision.invalid_edges)
    assert decision.hold.safe and report["hold"]["clearance"] >= MonitorParams().delta_exec
    # reopening the lower tunnel while holding: the next update repairs from the hold
    again = monitor.on_map_update(MapUpdate(remove=("debris_lower",)))
    assert again.decision.repaired and again.plan.task_success


def test_an_uncertain_region_over_the_active_passage_is_repaired_around(e2):
    monitor, base, arm = _monitor(e2)
    risk = RiskRegion("silt", (5.5, -2.0, 0.0), (6.5, -0.8, 4.0), 0.3)
    decision = monitor.on_map_update(MapUpdate(add_risks=(risk,)), base, arm)
    assert decision.decision.repaired, decision.reason
    plan = decision.plan
    assert monitor.field.risk(plan.base[:, :3]).max() < MonitorParams().sigma_g


def test_a_deployed_arm_is_recovered_to_transit_with_clearance(e2):
    env, query, planner, plan = e2
    monitor, base, arm = _monitor(e2, 0.97)
    assert np.linalg.norm(arm[:3] - monitor.uvms.transit_posture[:3]) > 0.3  # deploying
    target = plan.base[-1, :3] + np.array([0.0, 0.0, -0.45])
    decision = monitor.on_map_update(MapUpdate(add=(Sphere("silt", target, 0.2),)), base, arm)
    assert not decision.decision.retained
    rec = decision.recovery
    assert rec.accepted and not rec.skipped
    np.testing.assert_allclose(rec.arm[0], arm)
    assert np.linalg.norm(rec.arm[-1, :3] - monitor.uvms.transit_posture[:3]) <= 0.02
    assert rec.min_clearance >= MonitorParams().delta_exec


def test_the_direct_filter_rejects_a_corridor_that_returns_behind():
    p_c = np.array([5.0, 0.0, 2.0])
    goal = np.array([10.0, 0.0, 2.0])
    back = np.array([[5.0, 0.0, 2.0, 0.0], [3.0, 0.0, 2.0, 0.0], [3.0, 2.0, 2.0, 0.0]])
    ahead = np.array([[5.0, 0.0, 2.0, 0.0], [4.8, 0.5, 2.0, 0.0], [10.0, 0.0, 2.0, 0.0]])
    delta_back = MonitorParams().delta_back
    assert forward_progress(back, p_c, goal) < -delta_back
    assert forward_progress(ahead, p_c, goal) >= -delta_back


def test_a_repair_reuses_the_incrementally_updated_lattice(e2):
    monitor, base, arm = _monitor(e2)
    nominal = monitor.clearance
    decision = monitor.on_map_update(MapUpdate(add=(LOWER_CLOSED,)), base, arm)
    assert decision.decision.repaired
    assert monitor.clearance is not nominal and monitor.clearance.map_version == 1
    assert monitor.planner.passage.clearance_for(monitor.field) is monitor.clearance
    # updated near the changed field nodes only, and equal to a full build
    full = ReducedClearance.build(DistanceField.build(monitor.map), nominal.lattice, nominal.body)
    assert np.array_equal(monitor.clearance.phi, full.phi)


def test_bad_input_gets_a_typed_error_naming_it(e2):
    env, query, planner, plan = e2
    monitor, base, arm = _monitor(e2)
    new_map, _ = env.map.apply(MapUpdate(add=(Sphere("x", (1.0, 2.5, 0.5), 0.2),)))
    with pytest.raises(MonitorInputError, match="finite"):
        monitor.on_new_map(new_map, ((np.nan, 0, 0), (1, 1, 1)), base, arm)
    with pytest.raises(MonitorInputError, match="hi"):
        monitor.on_new_map(new_map, ((2, 2, 2), (1, 1, 1)), base, arm)
    with pytest.raises(MonitorInputError, match="not newer"):
        monitor.on_new_map(env.map, None, base, arm)
    with pytest.raises(MonitorInputError, match="map version 0"):
        ExecutionMonitor(planner).start(plan, new_map, np.array(query.w_T_g))
    with pytest.raises(MonitorInputError, match="base"):
        monitor.on_map_update(MapUpdate(), np.array([np.nan, 0, 0, 0]), arm)
    with pytest.raises(MonitorInputError, match="not in map"):
        monitor.on_map_update(MapUpdate(remove=("nope",)), base, arm)
    # a rejected update changed nothing
    assert monitor.map.version == 0 and monitor.plan is plan


def test_a_decision_crosses_the_wire_as_its_message(e2):
    from manta import msgs
    from manta.msgs_convert import monitor_decision_to_msg

    monitor, base, arm = _monitor(e2, 0.97)
    target = e2[3].base[-1, :3] + np.array([0.0, 0.0, -0.45])
    decision = monitor.on_map_update(MapUpdate(add=(Sphere("silt", target, 0.2),)), base, arm)
    wire = msgs.MonitorDecision.FromString(
        monitor_decision_to_msg(decision, 7, 8).SerializeToString()
    )
    assert msgs.MonitorDecision.Kind.Name(wire.decision) == decision.decision.name
    assert wire.plan_id == 7 and wire.map_version == 1 and wire.closest_index == decision.k_c
    assert np.asarray(wire.recovery_arm).reshape(-1, 5) == pytest.approx(decision.recovery.arm)
    assert wire.hold_yaw == pytest.approx(decision.hold.base[3])
    assert wire.stage_times_s["decision"] == pytest.approx(decision.timings["decision"])

"""Terminal goal basin: the model's IK, the reach bound that skips the screen, Delta_q."""

from __future__ import annotations

import numpy as np

from manta.model import ik
from manta.model.kinematics import body_poses, full_configuration, tool_position
from manta.plan.goal_basin import _arm_reach, goal_score, settle_terminals
from manta.plan.params import PassageParams

from .test_refine_fixtures import e2, e2_passage, e2_query, uvms


def test_arm_reach_bounds_the_tool_distance_from_the_first_joint_over_all_postures():
    desc = uvms().description
    shoulder, reach = _arm_reach(desc)
    rng = np.random.default_rng(3)
    arm = rng.uniform(desc.joint_lower, desc.joint_upper, (5000, 5))
    base = np.column_stack([rng.uniform(-3, 3, (5000, 3)), rng.uniform(-np.pi, np.pi, 5000)])
    q = full_configuration(base, arm)
    c, s = np.cos(base[:, 3]), np.sin(base[:, 3])
    origin = base[:, :3] + np.column_stack(
        [
            c * shoulder[0] - s * shoulder[1],
            s * shoulder[0] + c * shoulder[1],
            np.full(5000, shoulder[2]),
        ]
    )
    distance = np.linalg.norm(tool_position(desc, q) - origin, axis=1)
    assert distance.max() <= reach + 1e-9
    assert distance.max() > 0.9 * reach  # a bound, but not a loose one
    positions, _ = body_poses(desc, q[:1])
    first_joint = int(np.flatnonzero(desc.joint_index == 0)[0])
    np.testing.assert_allclose(positions[0, first_joint], origin[0], atol=1e-12)


def test_candidates_skipped_by_the_screen_cannot_reach_the_relaxed_bound():
    basin = e2_passage().basin
    target = e2_query().target_position
    skipped = np.flatnonzero(~np.isfinite(basin.e_reach))
    assert 0 < len(skipped) < basin.n_candidates
    pick = np.random.default_rng(0).choice(skipped, size=min(200, len(skipped)), replace=False)
    full = ik.solve(
        uvms().description,
        basin.states[pick],
        target[None],
        params=ik.IKParams(n_restarts=8, max_iterations=200),
    )
    assert np.all(full.residual > PassageParams().e_rel_max)


def test_validating_ik_prefers_the_start_nearest_solution_that_reaches_the_tolerance():
    desc = uvms().description
    basin = e2_passage().basin
    states = basin.states[basin.accepted]
    target = e2_query().target_position[None]
    params = ik.IKParams(n_restarts=6)
    plain = ik.solve(desc, states, target, params=params, rng=np.random.default_rng(5))
    near = ik.solve(
        desc, states, target, params=params, rng=np.random.default_rng(5), deployment_tolerance=0.01
    )
    q_tr = np.asarray(uvms().transit_posture)
    reached = plain.residual <= 0.01
    assert reached.any()
    assert np.all(near.residual[reached] <= 0.01)
    d_plain = np.linalg.norm(plain.solution[:, :3] - q_tr[:3], axis=1)
    d_near = np.linalg.norm(near.solution[:, :3] - q_tr[:3], axis=1)
    assert np.all(d_near[reached] <= d_plain[reached] + 1e-12)


def test_accepted_candidates_meet_the_task_with_the_deployed_arm_clear():
    basin = e2_passage().basin
    acc = basin.accepted
    assert len(acc) > 0
    assert np.all(basin.e_g[acc] <= PassageParams().task_tolerance)
    assert np.all(basin.body_clearance[acc] >= 0.0)
    q = full_configuration(basin.terminal_states[acc], basin.q_arm[acc])
    residual = np.linalg.norm(
        tool_position(uvms().description, q) - e2_query().target_position, axis=1
    )
    np.testing.assert_allclose(np.minimum(residual, basin.e_g[acc]), basin.e_g[acc], atol=1e-9)
    # sigma_g charges deployment: the best-ranked strict candidate deploys no more than
    # the median accepted one
    assert basin.delta_q[acc[0]] <= np.median(basin.delta_q[acc]) + 1e-9


def test_bad_ik_deployment_tolerance_names_the_argument():
    import pytest

    with pytest.raises(ValueError, match="deployment_tolerance"):
        ik.solve(uvms().description, np.zeros(4), [[0.5, 0, 0]], deployment_tolerance=-1.0)


def _validated(basin):
    """The validated candidates' lattice nodes and their validating IK postures, as the
    basin had them before settling (the IK redone at the nodes)."""
    chosen = np.flatnonzero(basin.screened)
    solved = ik.solve(
        uvms().description,
        basin.states[chosen],
        e2_query().target_position[None],
        params=ik.IKParams(n_restarts=3, max_iterations=45),
        rng=np.random.default_rng(0),
        deployment_tolerance=PassageParams().ik_accept,
    )
    reached = solved.residual <= PassageParams().ik_accept
    return basin.states[chosen[reached]], solved.solution[reached]


def test_settled_terminals_keep_the_tool_on_the_target_within_their_lattice_cell():
    params = PassageParams()
    field = e2()[1]
    nodes, q_hat = _validated(e2_passage().basin)
    target = e2_query().target_position
    out = settle_terminals(uvms(), field, nodes, q_hat, target, params, params.lattice_resolution)
    tool = tool_position(uvms().description, full_configuration(out.states, out.q_arm))
    assert np.all(np.linalg.norm(tool - target, axis=1) <= params.ik_accept + 1e-12)
    assert np.all(
        np.abs(out.states[:, :3] - nodes[:, :3]) <= 0.5 * params.lattice_resolution + 1e-9
    )
    turn = (out.states[:, 3] - nodes[:, 3] + np.pi) % (2 * np.pi) - np.pi
    assert np.all(np.abs(turn) <= np.pi / params.n_psi + 1e-9)
    # a settled pose (one that left its node) is clear of the map and of itself
    moved = np.any(out.states != nodes, axis=1)
    assert moved.mean() > 0.2
    q = full_configuration(out.states[moved], out.q_arm[moved])
    assert np.all(out.body_clearance[moved] >= 0.0)
    assert np.all(uvms().self_clearance(q).min(axis=1) >= 0.0)


def test_settling_never_scores_worse_than_the_node_and_folds_the_arm_somewhere():
    params = PassageParams()
    nodes, q_hat = _validated(e2_passage().basin)
    target = e2_query().target_position
    out = settle_terminals(uvms(), e2()[1], nodes, q_hat, target, params, 0.22)
    start = settle_terminals(
        uvms(), e2()[1], nodes, q_hat, target, params.replace(settle_iterations=0), 0.22
    )
    np.testing.assert_array_equal(start.states, nodes)
    assert np.all(out.sigma <= start.sigma)
    q_tr = np.asarray(uvms().transit_posture)
    folded = np.linalg.norm(out.q_arm - q_tr, axis=1) < np.linalg.norm(q_hat - q_tr, axis=1) - 0.05
    assert folded.mean() > 0.2
    # sigma_g is what it says: recomputed from the settled figures
    recomputed = goal_score(
        out.e_g,
        out.d_bt,
        out.e_psi,
        out.body_clearance,
        out.m_g,
        np.linalg.norm(out.q_arm - q_tr, axis=1),
        params,
    )
    valid = out.sigma < np.finfo(float).max
    assert valid.mean() > 0.5
    np.testing.assert_allclose(out.sigma[valid], recomputed[valid], rtol=1e-12)

"""The terminal goal basin: manipulation-ready base states around the target (paper eqs.
goal_hard_filter_refined, goal_relaxed_filter_refined, goal_score_refined).

For every lattice state r_g = (p_g^b, psi_g) near the target p_g:

- phi_g = phi_base(r_g), the reduced clearance;
- e_tool = ||p_e(r_g, q_a,tr) - p_g||, the tool residual in the compact transit posture;
- d_bt = ||p_g - p_g^b||, the base-target distance;
- e_psi = |wrap(psi_g - atan2(p_g,y - y_g, p_g,x - x_g))|, the target-facing yaw error.

Every candidate gets the cheap reachability screen, bounded damped least-squares IK on
(q1, q2, q3) from the transit posture with the base held (``manta.model.ik.quick_reach``:
N_quick = ``n_quick`` iterations, the model's reading of the paper's N_quick). The
``n_validate`` best by sigma_g, at distinct positions, get the validating solve
(``manta.model.ik.solve``: N_IK = ``n_ik`` starts of I_IK = ``i_ik`` iterations; of the
starts that reach ``ik_accept`` the one deploying the arm least wins). That gives
e_reach, e_g = min(e_tool, e_reach), the arm deployment Delta_q = ||q_hat - q_a,tr|| and
m_g = sqrt(det(J J^T + eps I)) (``manta.model.manipulability.isotropic``).

Screened candidates fall in the strict pool, the relaxed pool (looser thresholds, minus
the strict pool) or neither, and are ranked by sigma_g. A candidate goes on to corridor
extraction only if it also meets the task tolerance (paper eq. terminal_set_rewritten):
e_g <= epsilon_T and every sphere of the robot at (r_g, q_hat) clear of the map
(h_i >= 0), which the reduced clearance alone does not show once the arm deploys. The
spheres of ``params.contact_links`` (none by default) are left out.

The validated candidates are then settled off the lattice (``settle_terminals``): the
0.22 m, 30 deg lattice puts the base where the arm must unfold by whatever the cell's
offset to the ideal pose demands, and the base's own 4 DOF, within the cell, can take
that offset over so the arm stays compact (``terminal_states``, the corridor's end).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from manta.model import UVMS
from manta.model.description import TRANSIT_POSTURE
from manta.model.frames import wrap_angle
from manta.model.ik import IKParams
from manta.model.ik import quick_reach as ik_quick_reach
from manta.model.ik import solve as ik_solve
from manta.model.kinematics import (
    body_poses,
    full_configuration,
    pair_clearance,
    tool_and_arm_jacobian,
    tool_position,
)
from manta.model.manipulability import isotropic
from manta.plan.lattice import ReducedClearance
from manta.plan.params import PassageParams

STRICT, RELAXED, NO_POOL = 0, 1, -1


@dataclass(frozen=True)
class GoalBasin:
    """Every terminal candidate considered, with its screening figures (struct of arrays).

    ``accepted`` lists the candidates that go to corridor extraction, best first: the
    strict pool by sigma_g, then the relaxed pool by sigma_g.
    """

    target: np.ndarray
    indices: np.ndarray  # (C, 4) lattice indices
    states: np.ndarray  # (C, 4)
    phi: np.ndarray
    e_tool: np.ndarray
    d_bt: np.ndarray
    e_psi: np.ndarray
    screened: np.ndarray  # (C,) bool: got the IK screen
    e_reach: np.ndarray  # inf where not screened
    e_g: np.ndarray
    delta_q: np.ndarray
    m_g: np.ndarray
    q_arm: np.ndarray  # (C, n_a) arm estimate (transit where not screened)
    body_clearance: np.ndarray  # min_i h_i at (terminal_states, q_arm); nan where not screened
    terminal_states: np.ndarray  # (C, 4) settled base state (``states`` where not screened)
    pool: np.ndarray  # STRICT, RELAXED or NO_POOL
    sigma: np.ndarray  # inf outside the pools
    accepted: np.ndarray  # candidate numbers, best first

    @property
    def n_candidates(self) -> int:
        return len(self.states)

    def summary(self, k: int) -> dict:
        """Figures of candidate ``k`` as plain floats (for printing and JSON)."""
        return {
            "state": [float(v) for v in self.states[k]],
            "terminal_state": [float(v) for v in self.terminal_states[k]],
            "pool": {STRICT: "strict", RELAXED: "relaxed"}.get(int(self.pool[k]), "none"),
            "phi_g": float(self.phi[k]),
            "e_tool": float(self.e_tool[k]),
            "e_reach": float(self.e_reach[k]),
            "e_g": float(self.e_g[k]),
            "d_bt": float(self.d_bt[k]),
            "e_psi": float(self.e_psi[k]),
            "delta_q": float(self.delta_q[k]),
            "m_g": float(self.m_g[k]),
            "body_clearance": float(self.body_clearance[k]),
            "sigma_g": float(self.sigma[k]),
        }


def standoff_and_yaw_error(states: np.ndarray, target: np.ndarray):
    """d_bt = ||p_g - p_g^b|| and e_psi = |wrap(psi_g - atan2(p_g,y - y_g, p_g,x - x_g))| of
    base states (B, 4) toward the target (3,)."""
    d_bt = np.linalg.norm(states[:, :3] - target, axis=1)
    facing = np.arctan2(target[1] - states[:, 1], target[0] - states[:, 0])
    return d_bt, np.abs(wrap_angle(states[:, 3] - facing))


def goal_score(e_g, d_bt, e_psi, phi, m_g, delta_q, params: PassageParams) -> np.ndarray:
    """sigma_g (paper eq. goal_score_refined), elementwise."""
    w = params.score
    clear = np.minimum(phi, w.phi_cap)
    return (
        w.w_e * e_g
        + w.w_d * d_bt
        + w.w_psi * e_psi
        - w.w_phi * clear
        - w.w_m * m_g
        + w.w_q * delta_q
    )


def build_goal_basin(
    clearance: ReducedClearance,
    field,
    uvms: UVMS,
    target,
    params: PassageParams,
    rng: np.random.Generator,
) -> GoalBasin:
    """Screen and rank the lattice states around ``target`` (3,) [m].

    The IK is the model's (``manta.model.ik``, its reading of N_quick): every candidate
    gets the cheap screen (N_quick DLS iterations from q_a,tr); the ``n_validate`` best by
    sigma_g at distinct positions get the validating solve (N_IK starts of I_IK
    iterations, the deployment-nearest start that reaches the task tolerance wins)."""
    target = np.asarray(target, dtype=np.float64).reshape(3)
    lattice = clearance.lattice
    axes = lattice.axes()
    near = [np.flatnonzero(np.abs(a - target[k]) <= params.d_rel_max) for k, a in enumerate(axes)]
    n_a = len(uvms.transit_posture)
    if not all(len(n) for n in near):
        return _empty_basin(target, n_a)
    grid = np.stack(np.meshgrid(*near, np.arange(lattice.n_psi), indexing="ij"), -1)
    idx = grid.reshape(-1, 4)
    states = lattice.states(idx)
    d_bt, e_psi = standoff_and_yaw_error(states, target)
    phi = clearance.phi[tuple(idx.T)]
    keep = (
        (d_bt <= params.d_rel_max)
        & (d_bt >= params.d_bt_min)
        & (e_psi <= params.e_psi_rel_max)
        & (phi >= params.delta_b)
    )
    idx, states, d_bt, e_psi, phi = idx[keep], states[keep], d_bt[keep], e_psi[keep], phi[keep]
    c = len(idx)
    if c == 0:
        return _empty_basin(target, n_a)
    desc = uvms.description
    q_tr = np.broadcast_to(uvms.transit_posture, (c, n_a)).copy()
    e_tool = np.linalg.norm(uvms.tool_position(full_configuration(states, q_tr)) - target, axis=1)

    ik_params = IKParams(
        n_quick=params.n_quick,
        n_restarts=params.n_ik,
        max_iterations=params.i_ik,
        damping=params.ik_damping,
    )
    # no arm posture brings the tool farther than ``reach`` from the first joint: where
    # even that misses the relaxed bound the screen cannot put a candidate in a pool
    shoulder, reach = _arm_reach(desc)
    c_yaw, s_yaw = np.cos(states[:, 3]), np.sin(states[:, 3])
    p_shoulder = states[:, :3] + np.stack(
        [
            c_yaw * shoulder[0] - s_yaw * shoulder[1],
            s_yaw * shoulder[0] + c_yaw * shoulder[1],
            np.full(c, shoulder[2]),
        ],
        axis=1,
    )
    within = np.linalg.norm(p_shoulder - target, axis=1) - reach <= params.e_rel_max
    e_quick = np.full(c, np.inf)
    q_quick = q_tr.copy()
    if within.any():
        quick = ik_quick_reach(desc, states[within], target[None], ik_params)
        e_quick[within], q_quick[within] = quick.residual, quick.solution
    e_pre = np.minimum(e_tool, e_quick)
    q_pre = np.where((e_quick < e_tool)[:, None], q_quick, q_tr)
    m_pre = uvms.manipulability(full_configuration(states, q_pre), params.manipulability_eps)
    dq_pre = np.linalg.norm(q_pre - q_tr, axis=1)
    pre = goal_score(e_pre, d_bt, e_psi, phi, m_pre, dq_pre, params)
    pre = np.where(e_pre <= params.e_rel_max, pre, pre + 1e3)
    chosen = _pick_distinct_positions(np.argsort(pre, kind="stable"), idx, params.n_validate)

    screened = np.zeros(c, dtype=bool)
    screened[chosen] = True
    e_reach = e_quick.copy()
    q_arm = q_pre.copy()
    m_g = m_pre.copy()
    body_clearance = np.full(c, np.nan)
    terminal_states = states.copy()
    if len(chosen):
        solved = ik_solve(
            desc,
            states[chosen],
            target[None],
            q_start=q_tr[chosen],
            params=ik_params,
            rng=rng,
            deployment_tolerance=params.ik_accept,
        )
        better = solved.residual < e_quick[chosen]
        e_reach[chosen] = np.where(better, solved.residual, e_quick[chosen])
        q_arm[chosen] = np.where(better[:, None], solved.solution, q_pre[chosen])
        use_transit = e_tool[chosen] <= e_reach[chosen]
        q_arm[chosen[use_transit]] = q_tr[chosen[use_transit]]
        settled = settle_terminals(
            uvms, field, states[chosen], q_arm[chosen], target, params, lattice.resolution
        )
        terminal_states[chosen], q_arm[chosen] = settled.states, settled.q_arm
        d_bt[chosen], e_psi[chosen] = settled.d_bt, settled.e_psi
        body_clearance[chosen] = settled.body_clearance
        m_g[chosen] = settled.m_g
    e_g = np.minimum(e_tool, e_reach)
    if len(chosen):
        # the settled pose's own residual: its arm, not the node's transit posture, is
        # what the candidate hands on
        e_reach[chosen] = e_g[chosen] = settled.e_g
    delta_q = np.linalg.norm(q_arm - q_tr, axis=1)

    strict = (
        screened
        & (e_g <= params.e_tool_max)
        & (d_bt <= params.d_bt_max)
        & (e_psi <= params.e_psi_max)
    )
    relaxed = (
        screened
        & ~strict
        & (e_g <= params.e_rel_max)
        & (d_bt <= params.d_rel_max)
        & (e_psi <= params.e_psi_rel_max)
    )
    pool = np.full(c, NO_POOL)
    pool[relaxed] = RELAXED
    pool[strict] = STRICT
    validated_clearance = np.where(screened, body_clearance, phi)
    sigma = np.where(
        pool != NO_POOL,
        goal_score(e_g, d_bt, e_psi, validated_clearance, m_g, delta_q, params),
        np.inf,
    )
    meets_task = (pool != NO_POOL) & (e_g <= params.task_tolerance) & (body_clearance >= 0.0)
    accepted = np.flatnonzero(meets_task)
    accepted = accepted[np.lexsort((sigma[accepted], pool[accepted]))]
    return GoalBasin(
        target=target,
        indices=idx,
        states=states,
        phi=phi,
        e_tool=e_tool,
        d_bt=d_bt,
        e_psi=e_psi,
        screened=screened,
        e_reach=e_reach,
        e_g=e_g,
        delta_q=delta_q,
        m_g=m_g,
        q_arm=q_arm,
        body_clearance=body_clearance,
        terminal_states=terminal_states,
        pool=pool,
        sigma=sigma,
        accepted=accepted,
    )


@dataclass(frozen=True)
class SettledTerminals:
    """Validated candidates moved off the lattice (``settle_terminals``), per candidate."""

    states: np.ndarray  # (B, 4)
    q_arm: np.ndarray  # (B, n_a)
    e_g: np.ndarray
    d_bt: np.ndarray
    e_psi: np.ndarray
    body_clearance: np.ndarray
    m_g: np.ndarray
    sigma: np.ndarray


def settle_terminals(
    uvms: UVMS,
    field,
    states: np.ndarray,
    q_arm: np.ndarray,
    target: np.ndarray,
    params: PassageParams,
    resolution: float,
) -> SettledTerminals:
    """Let each validated candidate's base leave its lattice node, within its cell, so that
    the arm deploys less: the continuous counterpart of the lattice's coarse terminal pose.

    The tool position is 3-D and the base (x, y, z, psi) plus (q1, q2, q3) give 7 DOF:
    redundancy resolution steps the tool onto the target with damped least squares and,
    in the Jacobian's null space, folds the arm toward q_a,tr by ``settle_gain`` of its
    deployment per step while the base takes over the reach. The base stays within half a
    cell of its node (position) and half a yaw bin (yaw), so the corridor to the node still
    leads there. Folding brings the hull toward the target's structure, so every iterate
    is scored by sigma_g with its true body clearance and the best one is kept (the start,
    the lattice node with the validating IK, included): a candidate never gets worse.
    """
    target = np.asarray(target, dtype=float)
    b = len(states)
    q_tr = np.broadcast_to(uvms.transit_posture, (b, len(uvms.transit_posture)))
    limits = np.asarray(uvms.joint_limits)
    half_cell = 0.5 * resolution
    half_bin = math.pi / params.n_psi
    node = states.copy()
    r, q = states.copy(), q_arm.copy()
    checked = ~np.isin(np.asarray(uvms.sphere_links), params.contact_links)
    damping2 = params.ik_damping**2
    iterates = []
    for it in range(params.settle_iterations + 1):
        qf = full_configuration(r, q)
        tool, arm_jac = tool_and_arm_jacobian(uvms.description, qf)
        centres = uvms.sphere_centres(qf)
        ok = pair_clearance(centres, uvms.sphere_radii, uvms.self_pairs).min(axis=1) >= 0.0
        centres = centres[:, checked]
        d = field.value(centres.reshape(-1, 3)).reshape(centres.shape[:2])
        clear = np.min(d - uvms.sphere_radii[checked], axis=1)
        e_g = np.linalg.norm(target - tool, axis=1)
        d_bt, e_psi = standoff_and_yaw_error(r, target)
        m_g = isotropic(arm_jac, params.manipulability_eps)
        sigma = goal_score(e_g, d_bt, e_psi, clear, m_g, np.linalg.norm(q - q_tr, axis=1), params)
        # an iterate counts only while it still meets what validation asked of the node
        sigma = np.where(ok & (clear >= 0.0) & (e_g <= params.ik_accept), sigma, np.inf)
        if it == 0:
            sigma[~np.isfinite(sigma)] = np.finfo(float).max  # the start is always kept
        iterates.append((r.copy(), q.copy(), e_g, d_bt, e_psi, clear, m_g, sigma))
        if it == params.settle_iterations:
            break
        # a fold in the null space, then task-only corrections: the fold is a large step
        # and the tool drifts off by more than ik_accept within it
        for fold_gain in (params.settle_gain, 0.0, 0.0):
            r, q = _settle_step(uvms, r, q, target, q_tr, fold_gain, damping2)
            r[:, :3] = np.clip(r[:, :3], node[:, :3] - half_cell, node[:, :3] + half_cell)
            r[:, 3] = node[:, 3] + np.clip(wrap_angle(r[:, 3] - node[:, 3]), -half_bin, half_bin)
            q[:, :3] = np.clip(q[:, :3], limits[:3, 0], limits[:3, 1])
    # per candidate, the first iterate of least sigma
    best = np.argmin(np.stack([iterate[-1] for iterate in iterates]), axis=0)
    rows = np.arange(b)
    fields = zip(*iterates, strict=True)
    return SettledTerminals(*(np.stack(values)[best, rows] for values in fields))


def _settle_step(uvms: UVMS, r, q, target, q_tr, fold_gain: float, damping2: float):
    """One damped least-squares step of the tool onto ``target`` over (x, y, z, psi, q1, q2,
    q3), plus ``fold_gain`` of the arm's deployment folded back in the null space."""
    tool, arm_jac = tool_and_arm_jacobian(uvms.description, full_configuration(r, q))
    b = len(r)
    jac = np.concatenate(  # d tool / d (x, y, z, psi, q1, q2, q3), (B, 3, 7)
        [
            np.broadcast_to(np.eye(3), (b, 3, 3)),
            np.cross([0.0, 0.0, 1.0], tool - r[:, :3])[:, :, None],
            arm_jac,
        ],
        axis=2,
    )
    pinv = jac.transpose(0, 2, 1) @ np.linalg.inv(
        jac @ jac.transpose(0, 2, 1) + damping2 * np.eye(3)
    )
    fold = np.zeros((b, 7))
    fold[:, 4:] = -fold_gain * (q[:, :3] - q_tr[:, :3])
    null = fold - (pinv @ (jac @ fold[..., None]))[..., 0]
    step = (pinv @ (target - tool)[..., None])[..., 0] + null
    r, q = r.copy(), q.copy()
    r += step[:, :4]
    q[:, :3] += step[:, 4:]
    return r, q


def _arm_reach(desc) -> tuple[np.ndarray, float]:
    """The first arm joint's origin in the body frame (3,) and an upper bound [m] on the
    tool's distance from it over all arm postures: the sum of the fixed distances between
    successive joint origins of the tool's chain, and from the last to the tool."""
    q0 = full_configuration(np.zeros(4), np.asarray(TRANSIT_POSTURE, dtype=float))
    positions, _ = body_poses(desc, q0)
    chain, body = [], int(desc.tool_body)
    while body >= 0:
        if desc.joint_index[body] >= 0:
            chain.append(body)
        body = int(desc.body_parent[body])
    points = np.vstack([positions[0, chain[::-1]], tool_position(desc, q0)])
    return points[0], float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())


def _pick_distinct_positions(order: np.ndarray, idx: np.ndarray, n: int) -> np.ndarray:
    """The first ``n`` of ``order`` with pairwise distinct lattice positions."""
    picked: list[int] = []
    seen: set[tuple] = set()
    for k in order:
        key = tuple(idx[k, :3].tolist())
        if key in seen:
            continue
        seen.add(key)
        picked.append(int(k))
        if len(picked) == n:
            break
    return np.array(picked, dtype=np.int64)


def _empty_basin(target: np.ndarray, n_a: int) -> GoalBasin:
    e = np.zeros(0)
    return GoalBasin(
        target=target,
        indices=np.zeros((0, 4), dtype=np.int64),
        states=np.zeros((0, 4)),
        phi=e,
        e_tool=e,
        d_bt=e,
        e_psi=e,
        screened=np.zeros(0, dtype=bool),
        e_reach=e,
        e_g=e,
        delta_q=e,
        m_g=e,
        q_arm=np.zeros((0, n_a)),
        body_clearance=e,
        terminal_states=np.zeros((0, 4)),
        pool=np.zeros(0, dtype=np.int64),
        sigma=e,
        accepted=np.zeros(0, dtype=np.int64),
    )

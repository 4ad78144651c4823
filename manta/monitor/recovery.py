"""Hold and fixed-base arm recovery (paper eqs. fixed_base_arm_recovery, recovery_objective).

The held base pose r_bar is where the vehicle is, unless that configuration itself lost
clearance on the new map: then the nearest sample of the traversed prefix (walking back
from k_c) that keeps delta_exec with the current arm, else with the arm at transit.

With the base fixed at r_bar, the arm goes from q_a,cur to the transit posture q_a,tr
over N_r waypoints minimising

    J_r = sum_s w_env Phi_env(r_bar, q_s) + w_sm sum_s ||q_{s+1} - q_s||^2
          + w_tr ||q_N - q_a,tr||^2 + w_post sum_s ||q_s - q_a,tr||^2,
    s.t. q_0 = q_a,cur,  q_min <= q_s <= q_max,

over the active joints (q1, q2, q3: the ones Layer 2 moves; the wrist and jaws keep their
values, as in every plan) by L-BFGS-B with analytic gradients (Phi_env is the lower
level's, on the new field). It is accepted only if the terminal error is within tolerance
and the recovery, densified as certification does, keeps conservative clearance >=
delta_exec and is exactly collision free (map, boundary and self).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from manta.monitor.params import MonitorParams
from manta.plan.certification import CertStatus, densify
from manta.plan.refine_lower import N_ACTIVE, ArmModel, env_terms


@dataclass(frozen=True)
class HoldPose:
    """Where the vehicle holds: ``base`` (x, y, z, psi), the plan index it corresponds to,
    its conservative clearance with the arm as it is, and why it was chosen."""

    base: np.ndarray
    index: int
    clearance: float
    source: str  # "current", "prefix" or "none" (no safe pose found: the best one)

    @property
    def safe(self) -> bool:
        return self.source != "none"


@dataclass(frozen=True)
class ArmRecovery:
    """The recovery trajectory (N_r + 1, 5) and whether it was accepted, and why not."""

    arm: np.ndarray
    accepted: bool
    skipped: bool
    terminal_error: float
    min_clearance: float
    reason: str
    iterations: int = 0


def _clearance(uvms, field, q, keep) -> np.ndarray:
    h = uvms.env_clearance(q, field)
    return (h[:, keep] if keep is not None else h).min(axis=1)


def hold_pose(
    uvms, field, base_now, arm_now, plan_base, k_c: int, delta_exec: float, keep=None
) -> HoldPose:
    """r_bar: the current pose if its configuration keeps delta_exec on ``field``, else the
    nearest traversed-prefix sample (k_c back to 0) that does with the current arm, else
    with the arm at transit; failing all, the clearest of them (``source`` "none")."""
    base_now = np.asarray(base_now, dtype=float)
    arm_now = np.asarray(arm_now, dtype=float)
    q_now = uvms.full_configuration(base_now, arm_now)
    h_now = float(_clearance(uvms, field, q_now, keep)[0])
    if h_now >= delta_exec:
        return HoldPose(base_now.copy(), int(k_c), h_now, "current")
    prefix = np.asarray(plan_base[: k_c + 1][::-1], dtype=float)
    best = (h_now, base_now, k_c)
    for arm in (arm_now, uvms.transit_posture):
        h = _clearance(uvms, field, uvms.full_configuration(prefix, arm), keep)
        ok = np.flatnonzero(h >= delta_exec)
        if len(ok):
            j = int(ok[0])
            return HoldPose(prefix[j].copy(), int(k_c - j), float(h[j]), "prefix")
        j = int(np.argmax(h))
        if h[j] > best[0]:
            best = (float(h[j]), prefix[j], k_c - j)
    return HoldPose(np.array(best[1], dtype=float), int(best[2]), float(best[0]), "none")


class ArmRecoveryProblem:
    """J_r for one held base pose and one field (eq. recovery_objective)."""

    def __init__(self, model: ArmModel, field, base, arm_now, params: MonitorParams, ref):
        self.model, self.field, self.params = model, field, params
        self.base = np.asarray(base, dtype=float)
        self.arm_now = np.asarray(arm_now, dtype=float)
        self.q_tr = model.q_transit[:N_ACTIVE]
        self.env_margin = np.where(model.contact, 0.0, ref.m_env)
        self.beta = ref.beta
        self.n = params.n_r + 1

    def arm(self, z: np.ndarray) -> np.ndarray:
        """Waypoints (N_r + 1, 5) from the free ones z (N_r, 3): q_0 = q_a,cur."""
        out = np.broadcast_to(self.arm_now, (self.n, 5)).copy()
        out[1:, :N_ACTIVE] = z
        return out

    def evaluate(self, x: np.ndarray) -> tuple[float, np.ndarray]:
        p = self.params
        z = x.reshape(-1, N_ACTIVE)
        arm = self.arm(z)
        base = np.broadcast_to(self.base, (self.n, 4))
        q = self.model.configuration(base, arm[:, :N_ACTIVE], self.arm_now[3:])
        fw = self.model.forward(q)
        env, g_c, _ = env_terms(self.model, fw, self.field, self.env_margin, self.beta)
        g_arm = p.w_env_r * self.model.arm_gradient(fw, g_c)  # (n, 3)
        active = arm[:, :N_ACTIVE]
        step = np.diff(active, axis=0)
        dev = active - self.q_tr
        value = (
            p.w_env_r * env.sum()
            + p.w_sm_r * np.sum(step**2)
            + p.w_tr_r * np.sum(dev[-1] ** 2)
            + p.w_post_r * np.sum(dev**2)
        )
        g = g_arm + 2.0 * p.w_post_r * dev
        g[1:] += 2.0 * p.w_sm_r * step
        g[:-1] -= 2.0 * p.w_sm_r * step
        g[-1] += 2.0 * p.w_tr_r * dev[-1]
        return float(value), g[1:].ravel()

    def solve(self) -> tuple[np.ndarray, int]:
        s = np.linspace(0.0, 1.0, self.n)[1:, None]
        z0 = (1.0 - s) * self.arm_now[:N_ACTIVE] + s * self.q_tr
        lower = np.maximum(self.model.lower, -np.pi)
        upper = np.minimum(self.model.upper, np.pi)
        z0 = np.clip(z0, lower, upper)
        bounds = list(zip(np.tile(lower, len(z0)), np.tile(upper, len(z0)), strict=True))
        res = minimize(
            self.evaluate,
            z0.ravel(),
            jac=True,
            method="L-BFGS-B",
            bounds=bounds,
            options={"maxiter": self.params.recovery_iterations},
        )
        return self.arm(res.x.reshape(-1, N_ACTIVE)), int(res.nit)


def recover_arm(
    model: ArmModel, field, certifier, base, arm_now, params: MonitorParams, ref
) -> ArmRecovery:
    """Solve eq. fixed_base_arm_recovery at the held ``base`` and check it (see module).

    ``certifier`` is a ``TrajectoryCertifier`` of the new map (exact collision check);
    ``ref`` the refinement parameters (Phi_env's margin and sharpness)."""
    arm_now = np.asarray(arm_now, dtype=float)
    if arm_now.shape != (5,) or not np.all(np.isfinite(arm_now)):
        raise ValueError(f"arm_now must be 5 finite joint values, got {arm_now!r}")
    q_tr = model.q_transit[:N_ACTIVE]
    gap = float(np.linalg.norm(arm_now[:N_ACTIVE] - q_tr))
    if gap <= params.near_transit:
        return ArmRecovery(arm_now[None].copy(), True, True, gap, float("nan"), "near transit")
    problem = ArmRecoveryProblem(model, field, base, arm_now, params, ref)
    arm, iterations = problem.solve()
    error = float(np.linalg.norm(arm[-1, :N_ACTIVE] - q_tr))
    q = model.configuration(np.broadcast_to(base, (len(arm), 4)), arm[:, :N_ACTIVE], arm_now[3:])
    cert = certifier.certify(q)
    h = cert.min_clearance
    collides = cert.status is CertStatus.COLLISION
    if cert.status is CertStatus.LOW_CLEARANCE and h >= params.delta_exec:
        # below delta_cert but above delta_exec: the exact check did not run yet
        collides = bool(
            certifier.collides(densify(q, model.uvms.sphere_centres(q), certifier.check_step)).any()
        )
    if error > params.recovery_tolerance:
        reason = f"terminal arm error {error:.3f} rad > {params.recovery_tolerance} rad"
    elif not np.isfinite(h) or h < params.delta_exec:
        reason = f"min clearance {h:.3f} m < delta_exec = {params.delta_exec} m"
    elif collides:
        reason = "exact collision along the recovery (map, boundary or self)"
    else:
        return ArmRecovery(arm, True, False, error, h, "recovered", iterations)
    return ArmRecovery(arm, False, False, error, h, reason, iterations)

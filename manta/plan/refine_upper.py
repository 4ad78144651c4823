"""The upper level of Layer 2: the base B-spline (paper eq. upper_objective_refined).

J_up = w_l J_l + w_tube J_tube + J_anc + w_clr J_clr + w_align J_align + w_sm J_sm
     + lambda_low J_low^sur.

Every term is made dimensionless so that the paper's w_clr = 0.45 and lambda_low = 0.08
weigh against O(1) shaping terms (our normalisation; the paper gives no units):

- J_l = sum_k ||p_{k+1} - p_k|| / L (length relative to the corridor's);
- J_tube = mean_k (d_k / r_tube)^2 + w_out mean_k (sp(d_k - r_tube) / r_tube)^2, d_k the
  distance to the corridor point at the same normalised station;
- J_anc = w_anc mean_a (||p(u_a) - g_a|| / r_tube)^2 over the corridor anchors;
- J_clr = 1/2 sum_k [(sp(phi_pref - phibar_k) / phi_pref)^2 + exp(-phibar_k / phi_pref)]
  over the samples and the midpoints of the chords between them (the segments the
  certifier checks; a 0.3 m slab can fall between two samples: on the 120 benchmark
  queries the E3 nu = 1.2 median clearance rose from 0.030 to 0.040 m with them), summed
  (a gate is a few samples), with phibar_k the smin over the spheres' clearance:
  the transit-posture body at t = 0, the current arm at t >= 1 (eq.
  anchored_clearance_refined). The squared deficit holds phibar above phi_pref; the
  exponential keeps "biasing the path toward safer regions" beyond it (paper), with
  phi_pref as its length scale: without it a path stops at phi_pref, however wide the
  passage, wherever the tube and length terms pull (on 24 benchmark queries the median
  minimum clearance rose from 0.09 to 0.12 m with it);
- J_align = mean_k (1 - cos(psi_k - psi_ref,k)), psi_ref the corridor's lattice yaw;
- J_sm = mean_k ||p''_k||^2 / L^2 + mean_k psi'_k^2 (curvature and yaw variation);
- J_low^sur = the arm-dependent lower terms with the arm held: environment, cross-section
  and terminal task, differentiated through the base only.

The first control state is the start and is held; the rest move freely (L-BFGS-B).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize

from manta.model.frames import wrap_angle
from manta.plan.bspline import SplineBasis
from manta.plan.cross_section import CrossSections, smin, softplus
from manta.plan.refine_lower import ArmModel, env_terms
from manta.plan.refine_params import Ablation, RefinementParams

_LENGTH_EPS = 1e-8


@dataclass(frozen=True)
class CorridorReference:
    """The corridor polyline by normalised station: states (K, 4) with yaw unwrapped."""

    stations: np.ndarray  # (K,) in [0, 1]
    states: np.ndarray  # (K, 4)
    length: float
    anchors: np.ndarray  # anchor state indices

    @classmethod
    def from_corridor(
        cls, corridor, start_yaw: float | None = None, terminal: np.ndarray | None = None
    ) -> CorridorReference:
        """``terminal``: the settled terminal state (goal basin) that replaces the corridor's
        last lattice node, which lies within half a cell and half a yaw bin of it."""
        states = np.array(corridor.states, dtype=float)
        if terminal is not None:
            turn = wrap_angle(terminal[3] - states[-1, 3])
            states[-1] = (*terminal[:3], states[-1, 3] + turn)
        states[:, 3] = np.unwrap(states[:, 3])
        if start_yaw is not None:
            # the spline starts at the true start yaw: shift the unwrapped branch to it
            shift = np.round((start_yaw - states[0, 3]) / (2 * np.pi)) * 2 * np.pi
            states[:, 3] += shift
        length = float(corridor.length)
        stations = corridor.stations / length if length > 0 else np.linspace(0, 1, len(states))
        return cls(stations, states, length, corridor.anchor_indices())

    def at(self, u: np.ndarray) -> np.ndarray:
        u = np.clip(u, 0.0, 1.0)
        return np.column_stack([np.interp(u, self.stations, self.states[:, i]) for i in range(4)])

    def tangent(self, u: np.ndarray) -> np.ndarray:
        h = 0.5 / max(len(self.states), 2)
        t = self.at(np.clip(u + h, 0, 1))[:, :3] - self.at(np.clip(u - h, 0, 1))[:, :3]
        return t


@dataclass
class UpperResult:
    theta: np.ndarray
    samples: np.ndarray
    value: float
    terms: dict
    iterations: int


class UpperProblem:
    """J_up over control states for one corridor, with the arm of the last lower update."""

    def __init__(
        self,
        model: ArmModel,
        field,
        basis: SplineBasis,
        reference: CorridorReference,
        start: np.ndarray,
        target: np.ndarray,
        params: RefinementParams,
        ablation: Ablation,
        sections: CrossSections | None,
    ):
        self.model, self.field, self.basis, self.ref = model, field, basis, reference
        self.start = np.asarray(start, dtype=float)
        self.target = np.asarray(target, dtype=float)
        self.params, self.ablation = params, ablation
        self.sections = sections if ablation.cross_section else None
        self.gamma = reference.at(basis.u)
        anchor_u = reference.stations[reference.anchors]
        self.anchor_rows = basis.matrix_at(anchor_u)
        self.anchor_points = reference.states[reference.anchors, :3]
        self.clear_mask = ~model.contact
        self.env_margin = np.where(model.contact, 0.0, params.m_env)
        self.length = max(reference.length, 1e-3)

    def evaluate(
        self, theta: np.ndarray, arm: np.ndarray, clr_arm: np.ndarray, with_terms: bool = False
    ):
        """J_up and dJ/dTheta for arm samples ``arm`` (N+1, 5) (surrogate) and ``clr_arm``
        (the transit posture at t = 0, the current arm later) for the clearance term."""
        p, ab = self.params, self.ablation
        b = self.basis
        r, dr, ddr = b.evaluate(theta)
        n = len(r)
        g_r = np.zeros_like(r)
        g_dr = np.zeros_like(dr)
        g_ddr = np.zeros_like(ddr)
        terms = {}

        step = np.diff(r[:, :3], axis=0)
        seg = np.sqrt((step**2).sum(axis=1) + _LENGTH_EPS)
        terms["length"] = p.w_l * seg.sum() / self.length
        gs = p.w_l / self.length * step / seg[:, None]
        g_r[1:, :3] += gs
        g_r[:-1, :3] -= gs

        dev = r[:, :3] - self.gamma[:, :3]
        d = np.sqrt((dev**2).sum(axis=1) + _LENGTH_EPS)
        sp, slope = softplus(d - p.r_tube, p.beta)
        rt2 = p.r_tube**2
        terms["tube"] = p.w_tube * (np.mean(d**2) + p.tube_out_weight * np.mean(sp**2)) / rt2
        gd = p.w_tube / rt2 / n * (2 * d + p.tube_out_weight * 2 * sp * slope)
        g_r[:, :3] += (gd / d)[:, None] * dev

        pa = self.anchor_rows @ theta[:, :3]
        da = pa - self.anchor_points
        na = max(len(da), 1)
        terms["anchors"] = p.w_anc * float((da**2).sum()) / na / rt2
        g_theta = np.zeros_like(theta)
        g_theta[:, :3] += self.anchor_rows.T @ (2 * p.w_anc / na / rt2 * da)

        dpsi = r[:, 3] - self.gamma[:, 3]
        terms["align"] = p.w_align * float(np.mean(1 - np.cos(dpsi)))
        g_r[:, 3] += p.w_align / n * np.sin(dpsi)

        l2 = self.length**2
        terms["smooth"] = p.w_sm_up * (
            float(np.mean((ddr[:, :3] ** 2).sum(axis=1))) / l2 + float(np.mean(dr[:, 3] ** 2))
        )
        g_ddr[:, :3] += p.w_sm_up * 2 * ddr[:, :3] / (n * l2)
        g_dr[:, 3] += p.w_sm_up * 2 * dr[:, 3] / n

        w_clr = p.w_clr if ab.upper_clearance else 0.0
        if w_clr > 0:
            # the samples and the chords' midpoints between them: certification checks the
            # straight segments between samples, which cut corners a gate's edge sits on
            r_c = np.vstack([r, 0.5 * (r[:-1] + r[1:])])
            arm_c = np.vstack([clr_arm[:, :3], 0.5 * (clr_arm[:-1, :3] + clr_arm[1:, :3])])
            fw_clr = self.model.forward(self.model.configuration(r_c, arm_c, clr_arm[0, 3:]))
            dist, grad = self.field.value_and_gradient(fw_clr.centres.reshape(-1, 3))
            h = dist.reshape(len(r_c), -1) - self.model.radii
            hm = h[:, self.clear_mask]
            phibar, weights = smin(hm, p.tau_clr)
            sp, slope = softplus(p.phi_pref - phibar, p.beta)
            # summed, not averaged, over the samples: a gate is a few samples of a long
            # path, and a mean would dilute its deficit below the tube and anchor terms;
            # halved, as the midpoints double the count
            tail = np.exp(-phibar / p.phi_pref)
            terms["clearance"] = 0.5 * w_clr * float(np.sum((sp / p.phi_pref) ** 2 + tail))
            d_phibar = -0.5 * w_clr * (2 * sp * slope / p.phi_pref**2 + tail / p.phi_pref)
            g_h = np.zeros_like(h)
            g_h[:, self.clear_mask] = d_phibar[:, None] * weights
            g_c = g_h[..., None] * grad.reshape(len(r_c), -1, 3)
            g_rc = self.model.base_gradient(fw_clr, g_c)
            g_r += g_rc[:n]
            g_r[:-1] += 0.5 * g_rc[n:]
            g_r[1:] += 0.5 * g_rc[n:]

        lam = p.lambda_low if ab.arm_surrogate else 0.0
        if lam > 0:
            q = self.model.configuration(r, arm[:, :3], arm[0, 3:])
            fw = self.model.forward(q)
            env, g_c, _ = env_terms(self.model, fw, self.field, self.env_margin, p.beta)
            sur = p.w_env * env.sum()
            g_c = p.w_env * g_c
            if self.sections is not None:
                cross, g_cross, _ = self.sections.penalty(
                    fw.centres, self.model.radii, np.arange(n), p.m_cross, p.kappa
                )
                sur += p.w_cross * cross.sum()
                g_c = g_c + p.w_cross * g_cross
            err = fw.tool[-1] - self.target
            sur += p.w_task * float(err @ err)
            g_tool = np.zeros((n, 3))
            g_tool[-1] = 2 * p.w_task * err
            terms["surrogate"] = lam * sur
            g_r += lam * self.model.base_gradient(fw, g_c, g_tool)

        g_theta += b.B.T @ g_r + b.dB.T @ g_dr + b.ddB.T @ g_ddr
        value = float(sum(terms.values()))
        return (value, g_theta, terms) if with_terms else (value, g_theta)

    def solve(
        self, theta0: np.ndarray, arm: np.ndarray, clr_arm: np.ndarray, iterations: int
    ) -> UpperResult:
        theta0 = np.array(theta0, dtype=float)
        theta0[0] = self.start
        fixed = theta0[0].copy()

        def fun(x):
            theta = np.vstack([fixed, x.reshape(-1, 4)])
            value, g = self.evaluate(theta, arm, clr_arm)
            return value, g[1:].ravel()

        res = minimize(
            fun, theta0[1:].ravel(), jac=True, method="L-BFGS-B", options={"maxiter": iterations}
        )
        theta = np.vstack([fixed, res.x.reshape(-1, 4)])
        value, _, terms = self.evaluate(theta, arm, clr_arm, with_terms=True)
        return UpperResult(theta, self.basis.B @ theta, value, terms, int(res.nit))

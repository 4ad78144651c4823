"""Parameters of Layer 3, online feasibility monitoring and repair (paper section "Online
feasibility monitoring and replanning", Algorithm 2).

The paper names these quantities but gives no values for them; each default below is
chosen and justified beside its field. The repair's Layer 1 and Layer 2 keep the nominal
planner's own parameters (``PlannerParams``): a repair is planned exactly as a plan is.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, fields


@dataclass(frozen=True)
class MonitorParams:
    """Layer 3's tunables.

    Attributes:
        delta_exec: execution clearance delta_exec [m]: a suffix is kept iff its online
            clearance chi >= delta_exec (eq. online_suffix_feasibility), and a hold pose
            and an arm recovery must keep it too. 0.01 m = delta_cert, so a kept suffix
            would still pass the conservative half of certification on the new map.
        rho_z: envelope padding rho_Z [m] (eq. suffix_envelope). The filter is sound when a
            ball of rho_i + rho_Z that misses the affected zone Z keeps its clearance >=
            delta_exec on the new field: the trilinear ESDF can read up to half a voxel
            diagonal (0.07 m at 0.08 m voxels) below the true distance, and a risk region's
            sigma spreads one voxel (0.08 m) outside its box by interpolation; 0.15 m covers
            either plus delta_exec. The same padding widens the edge boxes A_e in the
            graph update, so the edges it skips keep their status under a full
            re-evaluation.
        delta_g: graph-level clearance margin delta_g [m] (eq. route_edge_status_update):
            an edge whose swept phi_base drops below it is invalid. 0.02 m = delta_b, the
            margin that defines the valid lattice set L every corridor was found in.
        sigma_g: risk threshold bar sigma_g [m] above which an edge is unknown rather than
            valid (eq. route_edge_status_update). 0.05 m: more than half the 0.08 m voxel,
            i.e. a risk that moves the conservative surface by a visible amount; the lattice
            states with sigma >= sigma_g are also left out of a repair's search.
        delta_back: backward tolerance delta_back [m] of the direct-repair filter (eq.
            direct_repair_filter). 0.44 m = two lattice cells: enough to back off the
            obstacle a cell or two and turn, far less than returning to an earlier branch
            (metres in every benchmark environment).
        delta_u: Delta_u [m]: branch candidates are graph nodes at least this far (arc length
            along the active plan) behind the current progress (eq. branch_aware_repair).
            0.5 m: one vehicle length; a node closer than that is the vehicle's own
            neighbourhood, which the direct repair already covers.
        max_branch_candidates: branch nodes tried (nearest behind first) before a safe hold.
        swept_margin: the Layer-1 swept reduced-body clearance test a repair corridor must
            pass [m]: the transit body touches nothing along the polyline (0). Layer 2 then
            certifies the refined trajectory at delta_cert.
        n_r: recovery waypoints N_r (eq. fixed_base_arm_recovery). 12: about 0.1 rad per
            step over the widest unfolding of the benchmark plans (~1.2 rad).
        w_env_r: weight of Phi_env in J_r (eq. recovery_objective), the lower level's w_env.
        w_sm_r, w_tr_r, w_post_r: smoothness, terminal and posture weights of J_r. The
            terminal term dominates (a recovery must end at q_a,tr), the posture term is a
            weak pull so intermediate waypoints fold early, smoothness spreads the motion.
        recovery_iterations: L-BFGS-B iterations of the recovery.
        recovery_tolerance: accepted terminal arm error ||q_N - q_a,tr|| [rad].
        near_transit: the recovery is skipped when the arm is already this close [rad].
    """

    delta_exec: float = 0.01
    rho_z: float = 0.15
    delta_g: float = 0.02
    sigma_g: float = 0.05
    delta_back: float = 0.44
    delta_u: float = 0.5
    max_branch_candidates: int = 4
    swept_margin: float = 0.0
    n_r: int = 12
    w_env_r: float = 3000.0
    w_sm_r: float = 1.0
    w_tr_r: float = 200.0
    w_post_r: float = 0.05
    recovery_iterations: int = 100
    recovery_tolerance: float = 0.02
    near_transit: float = 0.02

    def __post_init__(self) -> None:
        ranges = {
            "delta_exec": (0.0, 0.5),
            "rho_z": (0.0, 2.0),
            "delta_g": (0.0, 0.5),
            "sigma_g": (0.0, 5.0),
            "delta_back": (0.0, 10.0),
            "delta_u": (0.0, 100.0),
            "max_branch_candidates": (1, 64),
            "swept_margin": (-0.1, 0.5),
            "n_r": (1, 200),
            "w_env_r": (0.0, 1e7),
            "w_sm_r": (0.0, 1e7),
            "w_tr_r": (0.0, 1e7),
            "w_post_r": (0.0, 1e7),
            "recovery_iterations": (1, 10000),
            "recovery_tolerance": (1e-6, 1.0),
            "near_transit": (0.0, 1.0),
        }
        for name, (lo, hi) in ranges.items():
            value = getattr(self, name)
            ok = isinstance(value, int | float) and not isinstance(value, bool)
            if not (ok and math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"MonitorParams.{name} = {value!r}: must be in [{lo}, {hi}]")
        for name in ("max_branch_candidates", "n_r", "recovery_iterations"):
            if not isinstance(getattr(self, name), int):
                raise ValueError(f"MonitorParams.{name} = {getattr(self, name)!r}: an integer")

    def replace(self, **changes) -> MonitorParams:
        """A copy with some fields changed; an unknown name lists the valid ones."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"MonitorParams has no field {unknown}; valid: {sorted(names)}")
        return dataclasses.replace(self, **changes)

"""Parameters of the planning layers, one frozen dataclass per layer.

``PassageParams`` is Layer 1 (paper table "Main planning configuration", group
"Global reduced search"). Values the paper gives are its defaults; the others are
our choices, each documented beside its field.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields

from manta.plan.astar import TransitionWeights
from manta.plan.corridor import AnchorParams


@dataclass(frozen=True)
class GoalScoreWeights:
    """Weights of the terminal ranking sigma_g (paper eq. goal_score_refined).

    sigma_g = w_e e_g + w_d d_bt + w_psi e_psi - w_phi min(phi_g, phi_cap) - w_m m_g
              + w_q Delta_q.
    Not in the paper; chosen so that 1 cm of terminal error (w_e) weighs like 5 cm of
    standoff (w_d) or 10 deg of yaw error (w_psi): the task residual dominates, as the
    0.10 m success criterion demands. m_g of the 3-joint arm restricted to translation is
    O(1e-2) m^3/2, so w_m = 2 shifts sigma by O(0.02).
    The clearance term is phi_g before the IK validation and, once validated, the body
    clearance with the arm deployed (min over the spheres at the settled (r_g, q_hat)):
    that, not the transit posture's, bounds the plan's terminal margin. It saturates at
    phi_cap = 0.12 m, a little above the paper's 0.100 m median clearance, and w_phi = 30
    makes each missing centimetre weigh 0.3 rad of arm deployment; beyond the cap the
    arm folds (w_q = 1 charges a radian of deployment like a metre of standoff), so among
    clear poses the one that unfolds the arm least wins (paper: median arm motion 1.11
    rad). On 24 benchmark queries (two per environment and nu, seed 0) phi_cap = 0.15
    gave median arm motion 1.35 rad; 0.12 with the settling below 1.06 rad, median
    minimum clearance 0.12 m either way.
    """

    w_e: float = 5.0
    w_d: float = 1.0
    w_psi: float = 0.3
    w_phi: float = 30.0
    w_m: float = 2.0
    w_q: float = 1.0
    phi_cap: float = 0.12

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"GoalScoreWeights.{f.name} must be finite and >= 0, got {value}")


@dataclass(frozen=True)
class PassageParams:
    """Layer 1: conservative reduced lattice, terminal goal basin, A* corridor family.

    Paper values (table "Main planning configuration"):
        lattice_resolution: Delta_lat [m].
        n_psi: yaw bins.
        delta_b: reduced-space safety margin; L = {phi_base >= delta_b} [m].
        k_primary, k_fallback: corridors extracted: 1 primary, 2 fallbacks.
        phi_fallback: bar phi_fb [m]. The paper gives the value only. Our reading: the
            clearance floor of the fallback search. When L holds no path to any terminal
            candidate, Layer 1 searches the relaxed set {phi_base >= phi_fb} once and
            returns that corridor flagged degraded (validity_margin = phi_fb), so Layer 2
            can still try to certify it. Corridors of a normal answer all lie in L.
        e_tool_max, d_bt_max, e_psi_max: strict goal pool thresholds [m, m, rad].
        n_quick: DLS iterations of the quick IK screen every candidate gets, from the
            transit posture (the reading of ``manta.model.ik``, used project-wide).
        n_ik: starts of the validating IK solve (the transit posture, then uniform in the
            joint limits).
        i_ik: DLS iterations per start.

    Our choices:
        e_rel_max, d_rel_max, e_psi_rel_max: relaxed pool thresholds; the paper asks only
            that each is >= its strict counterpart. 1.5x the tool residual, +0.30 m of
            standoff, and any yaw (the arm can still reach sideways).
        d_bt_min: no candidate closer than this to the target [m] (the body would
            envelop it; 0.25 m ~ the hull's half-length).
        task_tolerance: epsilon_T of the terminal set, the 0.10 m task-success bound:
            candidates go to A* only if the validated residual meets it.
        contact_links: links whose spheres are left out of the validated terminal
            clearance. None by default: the benchmark targets are pre-grasp frames
            (``manta.world.environments``) and nothing touches the structure; a contact
            task (jaws closing on a target on its surface) would name ``("jaws",)``.
        ik_damping: lambda of the DLS step.
        n_validate: best-screened candidates (distinct positions) given the validating IK.
        ik_accept: a validating start that reaches this residual [m] counts as solved; the
            solved start deploying the arm least wins (small Delta_q, short arm motion).
        settle_iterations, settle_gain: the validated candidates' settling off the
            lattice (``goal_basin.settle_terminals``): iterations, and the fraction of
            the arm's deployment folded back per iteration in the task's null space.
            12 x 0.25 lets a 1.4 rad deployment fold to ~0.1 rad if the cell allows.
        manipulability_eps: epsilon_J of m_g.
        max_goals: best-ranked candidates handed to the multi-goal A*.
        terminal_weight: A* arrival cost per unit of (sigma_g - min sigma_g), so the
            search trades path cost against terminal quality: 3 makes a radian of arm
            deployment worth 3 m of path (with w_q = 1), so A* does not swap a compact
            terminal pose for a slightly shorter route to an unfolded one.
        relaxed_goal_cost: extra A* arrival cost of a relaxed-pool candidate: the relaxed
            pool is there for when strict screening is too conservative, so it is used
            when no strict candidate is reachable or it saves more than this much path.
        transition: A* transition cost weights (w_l, w_clr, eps, w_risk). w_clr = 0.01 m
            makes a step at 2 cm clearance cost ~1.5 steps of length, and one at 30 cm
            ~0.15: narrow passages are taken when they save length, not avoided.
        revisit_penalty: Pi added on entering a position of an earlier corridor's tube.
            0.5 = ~2.3 lattice steps of length per state: a fallback re-using a 3 m
            passage pays ~7 m, so any genuinely different branch wins.
        penalty_radius: reach of that tube [m], flooded from the corridor through free
            positions only (6-connected steps of one lattice cell): it spans the
            cross-section of the passage used, never crosses a wall. 1.1 m covers the
            widest benchmark passage (p + 0.8 m at nu = 1.8) from a corridor at its edge.
        share_radius: a state within this distance of an earlier corridor counts as
            shared [m]; 0.45 m is the refinement tube r_tube.
        max_shared_fraction: a fallback sharing more of its length with an earlier
            corridor (within share_radius) is a copy and is dropped.
        max_tube_fraction: a fallback lying along more of its length than this inside the
            geodesic penalty tubes of the earlier corridors is the same passage again (at
            another height or side) and is dropped.
        start_search: also accept the start's surrounding lattice states (cell corners,
            two nearest yaw bins) when its nearest state is not in L.
        anchors: anchor thresholds of the corridor.
        score: terminal ranking weights.
    """

    lattice_resolution: float = 0.22
    n_psi: int = 12
    delta_b: float = 0.02
    k_primary: int = 1
    k_fallback: int = 2
    phi_fallback: float = 0.005
    e_tool_max: float = 0.16
    d_bt_max: float = 1.10
    e_psi_max: float = math.radians(155.0)
    n_quick: int = 8
    n_ik: int = 3
    i_ik: int = 45
    e_rel_max: float = 0.24
    d_rel_max: float = 1.40
    e_psi_rel_max: float = math.pi
    d_bt_min: float = 0.25
    task_tolerance: float = 0.10
    contact_links: tuple[str, ...] = ()
    ik_damping: float = 0.05
    n_validate: int = 48
    settle_iterations: int = 12
    settle_gain: float = 0.25
    ik_accept: float = 0.01
    manipulability_eps: float = 1e-6
    max_goals: int = 8
    terminal_weight: float = 3.0
    relaxed_goal_cost: float = 2.0
    transition: TransitionWeights = field(default_factory=TransitionWeights)
    revisit_penalty: float = 0.5
    penalty_radius: float = 1.1
    share_radius: float = 0.45
    max_shared_fraction: float = 0.5
    max_tube_fraction: float = 0.8
    start_search: bool = True
    anchors: AnchorParams = field(default_factory=AnchorParams)
    score: GoalScoreWeights = field(default_factory=GoalScoreWeights)

    def __post_init__(self) -> None:
        def check(name: str, ok: bool, allowed: str) -> None:
            if not ok:
                raise ValueError(f"PassageParams.{name} = {getattr(self, name)!r}: {allowed}")

        check(
            "lattice_resolution", 0.02 <= self.lattice_resolution <= 2.0, "must be in [0.02, 2] m"
        )
        check("n_psi", isinstance(self.n_psi, int) and 1 <= self.n_psi <= 72, "must be in [1, 72]")
        check("delta_b", 0.0 < self.delta_b <= 0.5, "must be in (0, 0.5] m")
        check("k_primary", self.k_primary == 1, "must be 1 (one primary corridor)")
        check("k_fallback", 0 <= self.k_fallback <= 8, "must be in [0, 8]")
        check("phi_fallback", 0.0 <= self.phi_fallback <= self.delta_b, "must be in [0, delta_b] m")
        check("e_tool_max", 0.0 < self.e_tool_max <= 2.0, "must be in (0, 2] m")
        check("d_bt_max", 0.0 < self.d_bt_max <= 5.0, "must be in (0, 5] m")
        check("e_psi_max", 0.0 < self.e_psi_max <= math.pi, "must be in (0, pi] rad")
        check("e_rel_max", self.e_tool_max <= self.e_rel_max <= 2.0, "must be in [e_tool_max, 2] m")
        check("d_rel_max", self.d_bt_max <= self.d_rel_max <= 5.0, "must be in [d_bt_max, 5] m")
        check(
            "e_psi_rel_max",
            self.e_psi_max <= self.e_psi_rel_max <= math.pi,
            "must be in [e_psi_max, pi] rad",
        )
        check("d_bt_min", 0.0 <= self.d_bt_min < self.d_bt_max, "must be in [0, d_bt_max) m")
        check("task_tolerance", 0.0 < self.task_tolerance <= 1.0, "must be in (0, 1] m")
        check("n_quick", 1 <= self.n_quick <= 256, "must be in [1, 256]")
        check("n_ik", 1 <= self.n_ik <= 32, "must be in [1, 32]")
        check("i_ik", 1 <= self.i_ik <= 1000, "must be in [1, 1000]")
        check("ik_damping", 0.0 < self.ik_damping <= 10.0, "must be in (0, 10]")
        check("n_validate", 1 <= self.n_validate <= 1024, "must be in [1, 1024]")
        check("settle_iterations", 0 <= self.settle_iterations <= 200, "must be in [0, 200]")
        check("settle_gain", 0.0 <= self.settle_gain <= 1.0, "must be in [0, 1]")
        check(
            "ik_accept",
            0.0 < self.ik_accept <= self.task_tolerance,
            "must be in (0, task_tolerance] m",
        )
        check("manipulability_eps", 0.0 <= self.manipulability_eps <= 1.0, "must be in [0, 1]")
        check("max_goals", 1 <= self.max_goals <= 256, "must be in [1, 256]")
        check("terminal_weight", 0.0 <= self.terminal_weight <= 1e3, "must be in [0, 1000]")
        check("relaxed_goal_cost", 0.0 <= self.relaxed_goal_cost <= 1e3, "must be in [0, 1000]")
        check("revisit_penalty", 0.0 <= self.revisit_penalty <= 1e3, "must be in [0, 1000]")
        check("penalty_radius", 0.0 < self.penalty_radius <= 5.0, "must be in (0, 5] m")
        check("share_radius", 0.0 < self.share_radius <= 3.0, "must be in (0, 3] m")
        check("max_shared_fraction", 0.0 <= self.max_shared_fraction <= 1.0, "must be in [0, 1]")
        check("max_tube_fraction", 0.0 <= self.max_tube_fraction <= 1.0, "must be in [0, 1]")

    @property
    def n_corridors(self) -> int:
        return self.k_primary + self.k_fallback

    def replace(self, **changes) -> PassageParams:
        """A copy with some fields changed; an unknown name lists the valid ones."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"PassageParams has no field {unknown}; valid: {sorted(names)}")
        return dataclasses.replace(self, **changes)

"""Layer-1 route repair from the held state (paper eqs. direct_repair_filter,
branch_aware_repair).

Direct: Extract(r_c, r_g*) on the updated lattice, searched inside the forward half-space
and accepted only if it makes forward progress,

    min_{r in C} (p(r) - p_c)^T e_cg >= -delta_back,   e_cg = (p_g* - p_c) / ||p_g* - p_c||.

Branch: for graph nodes b at least Delta_u behind the current progress (nearest first),

    C_b = Extract(r_c, r_b) (+) C_{b->g},

where C_{b->g} is the route family's own stored path from b to a goal over edges still
valid (the reuse the graph is for), or Extract(r_b, r_g*) when none is. (+) drops the
duplicate junction state. Each candidate must lie in the updated valid set L (states
in uncertain regions, sigma >= sigma_g, left out) and pass the swept reduced-body test.
As in nominal Layer 1, only when L holds no repair is the search repeated in the relaxed
set {phi_base >= phi_fb} (``degraded``), without the swept test (nominal Layer 1's degraded
fallback has none either): Layer 2 still certifies whatever it returns.

Extract is the nominal planner's multi-goal A* (``manta.plan.astar``) on the updated
phi_base: the same lattice, cost and moves, nothing rebuilt.
"""

from __future__ import annotations

import heapq
import math
from dataclasses import dataclass

import numpy as np

from manta.monitor.params import MonitorParams
from manta.plan.astar import astar_search
from manta.plan.corridor import Corridor, CorridorRole, make_corridor
from manta.plan.lattice import ReducedClearance
from manta.plan.params import PassageParams
from manta.plan.passage import swept_clearance
from manta.plan.route_graph import EdgeStatus, NodeKind, RouteFamilyGraph


@dataclass(frozen=True)
class RepairCorridor:
    """A Layer-1 repair candidate: ``kind`` "direct" or "branch", through ``branch_node``."""

    kind: str
    corridor: Corridor
    branch_node: int | None
    forward: float  # min_{r in C} (p(r) - p_c)^T e_cg [m]
    swept: float  # swept reduced-body clearance [m]
    reused_edges: tuple[int, ...] = ()


@dataclass(frozen=True)
class Rejection:
    kind: str
    branch_node: int | None
    reason: str
    relaxed: bool = False  # found in the relaxed set {phi_base >= phi_fb}, not in L

    def __str__(self) -> str:
        via = "" if self.branch_node is None else f" via {self.branch_node}"
        where = " (relaxed set)" if self.relaxed else ""
        return f"{self.kind}{via}{where}: {self.reason}"


def forward_progress(states: np.ndarray, p_c: np.ndarray, p_goal: np.ndarray) -> float:
    """Left side of eq. direct_repair_filter for the corridor ``states``."""
    e = np.asarray(p_goal, dtype=float) - np.asarray(p_c, dtype=float)
    n = float(np.linalg.norm(e))
    if n < 1e-9:
        return 0.0
    return float(np.min((np.asarray(states)[:, :3] - p_c) @ (e / n)))


class RouteRepairSearch:
    """Direct and branch repair on one updated lattice.

    Args:
        clearance: phi_base of the updated map (incrementally updated by the monitor).
        field: the updated conservative field (swept test, risk lookups).
        graph: the route-family graph with this update's edge statuses.
        basin: the nominal plan's goal basin (terminal candidates, settled states).
        goal_terminal: graph goal node id -> its basin candidate number.
        terminal: the active plan's selected terminal r_g* (basin candidate number).
    """

    def __init__(
        self,
        clearance: ReducedClearance,
        field,
        graph: RouteFamilyGraph,
        basin,
        goal_terminal: dict[int, int],
        terminal: int,
        passage: PassageParams,
        params: MonitorParams,
        degraded: bool = False,
    ):
        self.clearance, self.field, self.graph = clearance, field, graph
        self.degraded = degraded
        self.margin = passage.phi_fallback if degraded else passage.delta_b
        self.basin, self.goal_terminal, self.terminal = basin, goal_terminal, int(terminal)
        self.passage, self.params = passage, params
        lattice = clearance.lattice
        positions = lattice.positions().reshape(-1, 3)
        self._positions, self._shape = positions, lattice.shape
        risky = (field.risk(positions) >= params.sigma_g).reshape(lattice.shape)
        self.valid = clearance.valid(self.margin) & ~risky[..., None]
        self.body = clearance.body
        self.expansions = 0

    # --- Extract -------------------------------------------------------------------------

    def _start_index(self, r) -> np.ndarray | None:
        lattice = self.clearance.lattice
        nearest = lattice.nearest_index(r)
        if self.valid[tuple(nearest)]:
            return nearest
        for idx in lattice.surrounding_indices(r):
            if self.valid[tuple(idx)]:
                return idx
        return None

    def _goals(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Goal lattice states: r_g* first, then the basin's other accepted candidates still
        in L, with the nominal arrival cost (terminal quality) so r_g* wins when reachable."""
        order = [self.terminal] + [int(c) for c in self.basin.accepted if c != self.terminal]
        order = order[: self.passage.max_goals]
        idx = self.basin.indices[order]
        keep = self.valid[tuple(idx.T)]
        cands = np.asarray(order)[keep]
        sigma = self.basin.sigma[cands]
        cost = self.passage.terminal_weight * (sigma - sigma.min()) if len(cands) else sigma
        return self.basin.indices[cands], np.asarray(cost, dtype=float), cands

    def extract(self, start_index, goals, goal_cost=None, valid=None):
        res = astar_search(
            self.clearance.phi,
            self.valid if valid is None else valid,
            start_index,
            goals,
            self.clearance.lattice.resolution,
            self.passage.transition,
            goal_cost,
        )
        self.expansions += res.expansions
        return res

    def _corridor(self, path: np.ndarray, cost: float, terminal: int) -> Corridor:
        return make_corridor(
            self.clearance.lattice.states(path),
            path,
            self.clearance.phi[tuple(path.T)],
            cost,
            CorridorRole.REPAIR,
            terminal,
            self.margin,
            self.clearance.map_version,
            self.passage.anchors,
        )

    def _swept_ok(self, swept: float) -> bool:
        # in the relaxed set the swept test is left to Layer 2's certification, as nominal
        # Layer 1's degraded fallback does: its corridors lie below delta_b by definition,
        # and their polylines cut corners the refined path does not (E4 nu=1.2's narrow
        # corridor: -0.042 m swept, certified at 0.049 m after refinement)
        return self.degraded or swept >= self.params.swept_margin

    def _swept_reason(self, swept: float) -> str:
        return f"swept clearance {swept:.3f} m < swept_margin = {self.params.swept_margin} m"

    # --- direct --------------------------------------------------------------------------

    def direct(self, r_c) -> RepairCorridor | Rejection:
        start = self._start_index(r_c)
        if start is None:
            return Rejection("direct", None, "no valid lattice state next to the held pose")
        goals, cost, cands = self._goals()
        if len(goals) == 0:
            return Rejection("direct", None, "no terminal candidate is in the updated L")
        # Extract inside the forward half-space {(p - p_c).e_cg >= -delta_back}: every path
        # found there passes the filter, and one is found whenever any forward corridor
        # exists (the unconstrained optimum may go back round while a forward one exists)
        p_c = np.asarray(r_c, dtype=float)[:3]
        e = self.basin.terminal_states[self.terminal][:3] - p_c
        e /= max(float(np.linalg.norm(e)), 1e-9)
        ahead = (self._positions - p_c) @ e >= -self.params.delta_back
        res = self.extract(start, goals, cost, self.valid & ahead.reshape(self._shape)[..., None])
        if not res.found:
            return Rejection(
                "direct",
                None,
                "backward only: no lattice path to a terminal candidate keeps "
                f"(p - p_c).e_cg >= -delta_back = {-self.params.delta_back} m",
            )
        terminal = int(cands[res.goal_slot])
        corridor = self._corridor(res.path, res.cost, terminal)
        p_goal = self.basin.terminal_states[self.terminal][:3]
        forward = forward_progress(corridor.states, np.asarray(r_c)[:3], p_goal)
        if forward < -self.params.delta_back:
            return Rejection(
                "direct",
                None,
                f"backward: min (p - p_c).e_cg = {forward:.2f} m < -delta_back = "
                f"{-self.params.delta_back} m",
            )
        swept = swept_clearance(self.body, self.field, corridor.states)
        if not self._swept_ok(swept):
            return Rejection("direct", None, self._swept_reason(swept))
        return RepairCorridor("direct", corridor, None, forward, swept)

    def reachable(self, r_c) -> bool:
        """Whether any terminal candidate is reachable from the held pose at all in this
        valid set: a branch route c -> b -> g lies in the same set, so when none is, no
        branch can be found and the search is skipped."""
        start = self._start_index(r_c)
        goals, cost, _ = self._goals()
        return start is not None and len(goals) > 0 and self.extract(start, goals, cost).found

    # --- branch --------------------------------------------------------------------------

    def branch_nodes(self, progress_now: float, node_progress: np.ndarray) -> list[int]:
        """B(k_c): nodes at least Delta_u behind, nearest behind first (goals excluded)."""
        limit = progress_now - self.params.delta_u
        nodes = [
            n.id
            for n in self.graph.nodes
            if n.kind is not NodeKind.GOAL and node_progress[n.id] <= limit
        ]
        return sorted(nodes, key=lambda n: -node_progress[n])

    def stored_path(self, node: int) -> tuple[list[int], int] | None:
        """Shortest path of valid edges from ``node`` to a goal node: (edge ids, goal)."""
        best: dict[int, float] = {node: 0.0}
        back: dict[int, int] = {}
        heap = [(0.0, node)]
        edges = [e for e in self.graph.edges if e.status is EdgeStatus.VALID]
        out: dict[int, list] = {}
        for e in edges:
            out.setdefault(e.tail, []).append(e)
        while heap:
            d, n = heapq.heappop(heap)
            if d > best.get(n, math.inf):
                continue
            if n in self.goal_terminal and n != node:
                path, m = [], n
                while m != node:
                    e = back[m]
                    path.append(e)
                    m = self.graph.edges[e].tail
                return path[::-1], n
            for e in out.get(n, []):
                nd = d + e.length
                if nd < best.get(e.head, math.inf):
                    best[e.head], back[e.head] = nd, e.id
                    heapq.heappush(heap, (nd, e.head))
        return None

    def branch(self, r_c, node: int) -> RepairCorridor | Rejection:
        lattice = self.clearance.lattice
        start = self._start_index(r_c)
        if start is None:
            return Rejection("branch", node, "no valid lattice state next to the held pose")
        b_state = self.graph.nodes[node].state
        b_index = lattice.nearest_index(b_state)
        if not self.valid[tuple(b_index)]:
            return Rejection("branch", node, "the branch node is not in the updated L")
        to_b = self.extract(start, b_index[None])
        if not to_b.found:
            return Rejection("branch", node, "no lattice path from the held pose to the node")
        stored = self.stored_path(node)
        reused: tuple[int, ...] = ()
        if stored is not None:
            edge_ids, goal = stored
            states = np.vstack([self.graph.edges[e].states for e in edge_ids])
            tail = np.array([lattice.nearest_index(s) for s in states])
            terminal = self.goal_terminal[goal]
            cost_bg = float(sum(self.graph.edges[e].length for e in edge_ids))
            reused = tuple(edge_ids)
        else:
            goals, cost, cands = self._goals()
            if len(goals) == 0:
                return Rejection("branch", node, "no terminal candidate is in the updated L")
            res = self.extract(b_index, goals, cost)
            if not res.found:
                return Rejection("branch", node, "no lattice path from the node to a goal")
            tail, terminal, cost_bg = res.path, int(cands[res.goal_slot]), res.cost
        path = np.vstack([to_b.path, tail])
        keep = np.ones(len(path), dtype=bool)
        keep[1:] = np.any(path[1:] != path[:-1], axis=1)  # (+): no duplicate junction states
        path = path[keep]
        if not self.valid[tuple(path.T)].all():
            return Rejection("branch", node, "the stored route leaves the updated L")
        corridor = self._corridor(path, to_b.cost + cost_bg, terminal)
        swept = swept_clearance(self.body, self.field, corridor.states)
        if not self._swept_ok(swept):
            return Rejection("branch", node, self._swept_reason(swept))
        p_goal = self.basin.terminal_states[terminal][:3]
        forward = forward_progress(corridor.states, np.asarray(r_c)[:3], p_goal)
        return RepairCorridor("branch", corridor, node, forward, swept, reused)

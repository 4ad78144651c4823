"""Route-family graph edge statuses under a map update (paper eq. route_edge_status_update).

    s_e = s_e(previous)   if A_e does not meet Z
          invalid         if min_{r in C_e} phi_base(r) < delta_g
          unknown         if max_{r in C_e} sigma(p(r)) >= bar sigma_g
          valid           otherwise

phi_base is the transit body's reduced clearance on the new conservative field, taken
along the edge's polyline (the swept test every corridor passes: ``passage.swept_clearance``),
sigma the map-risk field at the same points. The boxes A_e are padded by rho_Z for the
intersection test, the padding that makes the envelope filter sound, so an edge that is
skipped keeps the status a full re-evaluation would give it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from manta.plan.lattice import TransitBody
from manta.plan.passage import swept_clearance
from manta.plan.route_graph import EdgeStatus, RouteEdge, RouteFamilyGraph
from manta.world.primitives import Aabb

_RISK_STEP = 0.04  # the swept test's step


@dataclass(frozen=True)
class EdgeUpdate:
    """What the update did to the graph: re-evaluated edges, changed statuses, the sets."""

    evaluated: tuple[int, ...]
    changed: dict = field(default_factory=dict)  # edge id -> (old, new) EdgeStatus
    clearance: dict = field(default_factory=dict)  # edge id -> swept phi_base [m]
    risk: dict = field(default_factory=dict)  # edge id -> max sigma [m]
    invalid: tuple[int, ...] = ()
    unknown: tuple[int, ...] = ()


def edge_risk(field_, states: np.ndarray) -> float:
    """max sigma(p(r)) along an edge's polyline, sampled at the swept test's step."""
    pos = np.asarray(states)[:, :3]
    if len(pos) > 1:
        seg = np.linalg.norm(np.diff(pos, axis=0), axis=1)
        n = np.maximum(1, np.ceil(seg / _RISK_STEP).astype(int))
        idx = np.repeat(np.arange(len(seg)), n)
        frac = np.concatenate([np.arange(k) / k for k in n])[:, None]
        pos = np.vstack([pos[idx] + frac * (pos[idx + 1] - pos[idx]), pos[-1:]])
    return float(field_.risk(pos).max())


def evaluate_edge(
    edge: RouteEdge, body: TransitBody, field_, delta_g: float, sigma_g: float
) -> tuple[EdgeStatus, float, float]:
    """The status eq. route_edge_status_update gives ``edge`` on ``field_`` (and why)."""
    phi = swept_clearance(body, field_, edge.states)
    risk = edge_risk(field_, edge.states)
    if phi < delta_g:
        return EdgeStatus.INVALID, phi, risk
    if risk >= sigma_g:
        return EdgeStatus.UNKNOWN, phi, risk
    return EdgeStatus.VALID, phi, risk


def update_edge_status(
    graph: RouteFamilyGraph,
    body: TransitBody,
    field_,
    zone: Aabb | None,
    delta_g: float,
    sigma_g: float,
    padding: float,
    map_version: int,
) -> EdgeUpdate:
    """Re-evaluate only the edges whose padded box meets ``zone``; write their statuses and
    the map version into ``graph`` (in place) and say what changed. ``zone`` None (a full
    re-evaluation) checks every edge."""
    if zone is None:
        edges = list(graph.edges)
    else:
        box = zone.dilate(padding)
        edges = graph.edges_intersecting(box.lo, box.hi)
    changed, clear, risk = {}, {}, {}
    for e in edges:
        status, phi, sigma = evaluate_edge(e, body, field_, delta_g, sigma_g)
        clear[e.id], risk[e.id] = phi, sigma
        if status is not e.status:
            changed[e.id] = (e.status, status)
        e.status = status
        e.map_version = int(map_version)
    graph.map_version = int(map_version)
    return EdgeUpdate(
        evaluated=tuple(e.id for e in edges),
        changed=changed,
        clearance=clear,
        risk=risk,
        invalid=tuple(e.id for e in graph.edges if e.status is EdgeStatus.INVALID),
        unknown=tuple(e.id for e in graph.edges if e.status is EdgeStatus.UNKNOWN),
    )


def node_progress(graph: RouteFamilyGraph, plan_base: np.ndarray, radius: float) -> np.ndarray:
    """Stored progress of every node: the arc length along the active plan at its closest
    sample, for nodes within ``radius`` of the plan (inf for the others: off this route)."""
    base = np.asarray(plan_base)[:, :3]
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(base, axis=0), axis=1))])
    out = np.full(len(graph.nodes), math.inf)
    for n in graph.nodes:
        d = np.linalg.norm(base - n.state[:3], axis=1)
        k = int(np.argmin(d))
        if d[k] <= radius:
            out[n.id] = s[k]
    return out

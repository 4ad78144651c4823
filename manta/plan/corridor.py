"""The corridor Layer 1 hands to Layer 2: a polyline of lattice states with stations and anchors.

A corridor C = (g_0 .. g_K) is the A* path through the valid reduced set L, each
state g_j = (x, y, z, psi) (paper section "Corridor-conditioned local refinement",
Gamma^(m) and g_j^(m)). Beside the states it carries:

- stations s_j: cumulative translational arclength [m], s_0 = 0;
- the reduced clearance phi_base(g_j) of every state;
- anchors: states the refinement must respect: the start, the goal, strong turns,
  vertical reversals and low-clearance local minima (the gates).

``shared_fraction`` measures how much of one corridor's length runs within a
radius of another: the route family keeps corridors that share little.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np


class AnchorKind(enum.Enum):
    START = "start"
    GOAL = "goal"
    TURN = "turn"
    VERTICAL_REVERSAL = "vertical_reversal"
    LOW_CLEARANCE = "low_clearance"


class CorridorRole(enum.Enum):
    PRIMARY = "primary"
    FALLBACK = "fallback"
    REPAIR = "repair"  # found by the monitor's route repair (manta.monitor)


@dataclass(frozen=True)
class AnchorParams:
    """Thresholds that mark a state as an anchor.

    Attributes:
        turn_angle_min: heading change over ``turn_window`` states either side that
            counts as a strong turn [rad].
        turn_window: states either side used to measure a heading (a 26-connected
            staircase turns 45 deg every step; the window looks past it).
        low_clearance_max: a clearance local minimum below this is a gate [m]
            (phi_crit of the paper's configuration table).
    """

    turn_angle_min: float = math.radians(40.0)
    turn_window: int = 2
    low_clearance_max: float = 0.20

    def __post_init__(self) -> None:
        if not 0.0 < self.turn_angle_min < math.pi:
            raise ValueError(
                f"AnchorParams.turn_angle_min must be in (0, pi) rad, got {self.turn_angle_min}"
            )
        if self.turn_window < 1:
            raise ValueError(f"AnchorParams.turn_window must be >= 1, got {self.turn_window}")
        if self.low_clearance_max <= 0.0:
            raise ValueError(
                f"AnchorParams.low_clearance_max must be > 0 m, got {self.low_clearance_max}"
            )


@dataclass(frozen=True)
class Anchor:
    index: int
    kind: AnchorKind


@dataclass(frozen=True)
class Corridor:
    """One corridor of the route family.

    Attributes:
        states: (K, 4) reduced states (x, y, z, psi) [m, rad].
        indices: (K, 4) lattice indices of the states.
        clearance: (K,) phi_base at each state [m].
        stations: (K,) cumulative translational arclength [m].
        anchors: anchor states, ordered by index.
        cost: A* cost of the corridor (goal cost included).
        role: primary or fallback.
        terminal: index of its terminal candidate in the goal basin's list.
        validity_margin: the clearance every state satisfies (delta_b, or phi_fb for
            a degraded corridor found only in the relaxed set).
        map_version: map version the clearance was computed at.
    """

    states: np.ndarray
    indices: np.ndarray
    clearance: np.ndarray
    stations: np.ndarray
    anchors: tuple[Anchor, ...]
    cost: float
    role: CorridorRole
    terminal: int
    validity_margin: float
    map_version: int
    metrics: dict = field(default_factory=dict)

    @property
    def length(self) -> float:
        return float(self.stations[-1])

    @property
    def min_clearance(self) -> float:
        return float(self.clearance.min())

    def anchor_indices(self, kind: AnchorKind | None = None) -> np.ndarray:
        return np.array(
            [a.index for a in self.anchors if kind is None or a.kind is kind], dtype=np.int64
        )

    def shared_fraction(self, other: Corridor, radius: float) -> float:
        """Fraction of this corridor's length lying within ``radius`` of ``other``'s states."""
        return shared_fraction(self.states[:, :3], other.states[:, :3], radius)


def stations_of(positions: np.ndarray) -> np.ndarray:
    """Cumulative arclength along a polyline of (K, 3) positions."""
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _segment_weights(positions: np.ndarray) -> np.ndarray:
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    weights = np.zeros(len(positions))
    weights[:-1] += 0.5 * steps
    weights[1:] += 0.5 * steps
    return weights


def shared_fraction(positions: np.ndarray, other: np.ndarray, radius: float) -> float:
    """Length fraction of polyline ``positions`` within ``radius`` of any of ``other``'s points."""
    if radius <= 0:
        raise ValueError(f"radius must be > 0 m, got {radius}")
    weights = _segment_weights(positions)
    total = weights.sum()
    if total <= 0.0:
        return 1.0
    dist2 = np.sum((positions[:, None, :] - other[None, :, :]) ** 2, axis=2)
    close = dist2.min(axis=1) <= radius * radius
    return float(weights[close].sum() / total)


def _turn_anchors(positions: np.ndarray, params: AnchorParams) -> list[int]:
    k = len(positions)
    w = params.turn_window
    if k < 2 * w + 1:
        return []
    centre = np.arange(w, k - w)
    incoming = positions[centre] - positions[centre - w]
    outgoing = positions[centre + w] - positions[centre]
    norms = np.linalg.norm(incoming, axis=1) * np.linalg.norm(outgoing, axis=1)
    cos = np.einsum("ij,ij->i", incoming, outgoing) / np.maximum(norms, 1e-12)
    angle = np.arccos(np.clip(cos, -1.0, 1.0))
    angle[norms < 1e-12] = 0.0
    above = angle >= params.turn_angle_min
    anchors = []
    # one anchor per run of over-threshold states: the sharpest one
    run_start = None
    for i, flag in enumerate(np.append(above, False)):
        if flag and run_start is None:
            run_start = i
        elif not flag and run_start is not None:
            best = run_start + int(np.argmax(angle[run_start:i]))
            anchors.append(int(centre[best]))
            run_start = None
    return anchors


def _vertical_reversal_anchors(z: np.ndarray) -> list[int]:
    dz = np.diff(z)
    moving = np.flatnonzero(np.abs(dz) > 1e-9)
    anchors = []
    for a, b in zip(moving[:-1], moving[1:], strict=True):
        if np.sign(dz[a]) != np.sign(dz[b]):
            # the extremum holds from state a+1 to state b: anchor its middle
            anchors.append(int((a + 1 + b) // 2))
    return anchors


def _low_clearance_anchors(clearance: np.ndarray, params: AnchorParams) -> list[int]:
    k = len(clearance)
    anchors = []
    i = 1
    while i < k - 1:
        j = i
        while j + 1 < k - 1 and clearance[j + 1] == clearance[i]:
            j += 1
        if (
            clearance[i - 1] > clearance[i]
            and clearance[j + 1] > clearance[j]
            and clearance[i] < params.low_clearance_max
        ):
            anchors.append((i + j) // 2)
        i = j + 1
    return anchors


def find_anchors(
    positions: np.ndarray, clearance: np.ndarray, params: AnchorParams = AnchorParams()
) -> tuple[Anchor, ...]:
    """Anchor states of a corridor: start, goal, strong turns, vertical reversals, gates.

    A state may carry several kinds; each (index, kind) appears once, ordered by index.
    """
    k = len(positions)
    found = {(0, AnchorKind.START), (k - 1, AnchorKind.GOAL)}
    found.update((i, AnchorKind.TURN) for i in _turn_anchors(positions, params))
    found.update(
        (i, AnchorKind.VERTICAL_REVERSAL) for i in _vertical_reversal_anchors(positions[:, 2])
    )
    found.update((i, AnchorKind.LOW_CLEARANCE) for i in _low_clearance_anchors(clearance, params))
    order = list(AnchorKind)
    return tuple(
        Anchor(i, kind) for i, kind in sorted(found, key=lambda a: (a[0], order.index(a[1])))
    )


def make_corridor(
    states: np.ndarray,
    indices: np.ndarray,
    clearance: np.ndarray,
    cost: float,
    role: CorridorRole,
    terminal: int,
    validity_margin: float,
    map_version: int,
    anchor_params: AnchorParams = AnchorParams(),
) -> Corridor:
    """Build a corridor from the states of an A* path (at least one state)."""
    states = np.asarray(states, dtype=np.float64)
    if states.ndim != 2 or states.shape[1] != 4 or len(states) == 0:
        raise ValueError(f"states must have shape (K >= 1, 4), got {states.shape}")
    clearance = np.asarray(clearance, dtype=np.float64)
    if clearance.shape != (len(states),):
        raise ValueError(f"clearance must have shape ({len(states)},), got {clearance.shape}")
    return Corridor(
        states=states,
        indices=np.asarray(indices, dtype=np.int64),
        clearance=clearance,
        stations=stations_of(states[:, :3]),
        anchors=find_anchors(states[:, :3], clearance, anchor_params),
        cost=float(cost),
        role=role,
        terminal=int(terminal),
        validity_margin=float(validity_margin),
        map_version=int(map_version),
    )

"""The active plan's suffix under a map update: closest index, envelope filter, online
clearance (paper eqs. suffix_envelope, update_intersection_filter,
online_suffix_feasibility).

    k_c      = closest plan index to the vehicle (never behind the last one by more than
               a few samples: progress is monotone along a plan)
    E(k_c)   = U_{k in I(k_c)} U_i B(c_i(q_k), rho_i + rho_Z)
    Z n E = {}  =>  the suffix is retained with no recheck
    chi(k_c) = min_{q in S(k_c)} min_i [d_c(c_i(q)) - rho_i]

I(k_c) is every sample from k_c on (plans hold at most a few hundred), S(k_c) those samples
plus the configurations interpolated between them with the certifier's densification
rule (no sphere moves more than ``check_step`` between checked configurations).
"""

from __future__ import annotations

import numpy as np

from manta.plan.certification import densify
from manta.world.primitives import Aabb

# samples the progress may move back (a vehicle pushed back by a disturbance)
_BACKTRACK = 3


def closest_index(base: np.ndarray, position, previous: int = 0) -> int:
    """Closest plan sample k_c to ``position`` (3,) among k >= previous - a few samples."""
    base = np.asarray(base, dtype=float)
    p = np.asarray(position, dtype=float).reshape(-1)[:3]
    if p.shape != (3,) or not np.all(np.isfinite(p)):
        raise ValueError(f"position must be 3 finite values, got {position!r}")
    first = max(0, min(int(previous), len(base) - 1) - _BACKTRACK)
    d = np.linalg.norm(base[first:, :3] - p, axis=1)
    return first + int(np.argmin(d))


def arclength(base: np.ndarray) -> np.ndarray:
    """Cumulative translational arc length s_k along the plan's base path [m]."""
    steps = np.linalg.norm(np.diff(np.asarray(base)[:, :3], axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(steps)])


def envelope_meets(centres: np.ndarray, radii: np.ndarray, zone: Aabb) -> bool:
    """Whether Z meets E: any ball B(c, r) of (K, S, 3) centres, (S,) radii meets the box."""
    lo, hi = np.asarray(zone.lo), np.asarray(zone.hi)
    nearest = np.clip(centres, lo, hi)
    gap2 = np.sum((centres - nearest) ** 2, axis=-1)
    return bool(np.any(gap2 <= np.asarray(radii) ** 2))


def suffix_clearance(
    uvms, field, q_suffix: np.ndarray, check_step: float, keep: np.ndarray | None = None
) -> tuple[float, int]:
    """chi over S(k_c): the suffix (K, 11) and its interpolated configurations.

    Returns chi [m] and |S(k_c)|. ``keep`` masks the spheres that count (the certifier's:
    contact links excepted)."""
    q_suffix = np.asarray(q_suffix, dtype=float)
    if len(q_suffix) > 1:
        dense = densify(q_suffix, uvms.sphere_centres(q_suffix), check_step)
    else:
        dense = q_suffix
    h = uvms.env_clearance(dense, field)
    if keep is not None:
        h = h[:, keep]
    return float(h.min()), len(dense)

"""manta's values (maps, primitives, vectors, plans) <-> their wire messages: the one conversion.

Pure functions over :mod:`manta.msgs`; services, the simulator's side channel
and ``manta view`` all go through here, so a map reads back the same wherever
it travels. Quaternions on the wire are (x, y, z, w) (foxglove order); an
all-zero orientation means identity (proto3's unset default).

    message = map_to_msg(world_map, name="tank")
    assert map_from_msg(message) == world_map
"""

from __future__ import annotations

import math

import numpy as np

from manta import msgs
from manta.model.frames import quat_wxyz_to_matrix
from manta.world.map import Map, RiskRegion
from manta.world.primitives import Aabb, Box, Capsule, Cylinder, Sphere

__all__ = [
    "array3",
    "has_map",
    "map_from_msg",
    "map_to_msg",
    "plan_arrays",
    "plan_joint_positions",
    "primitive_from_msg",
    "primitive_to_msg",
    "primitives_from_map_msg",
    "quat_xyzw_of_matrix",
    "scene_of_map",
    "vec3",
    "yaw_of",
]

_KIND_OF_NAME = {
    "box": msgs.Primitive.BOX,
    "sphere": msgs.Primitive.SPHERE,
    "cylinder": msgs.Primitive.CYLINDER,
    "capsule": msgs.Primitive.CAPSULE,
}


def vec3(values) -> msgs.Vector3:
    x, y, z = values
    return msgs.Vector3(x=float(x), y=float(y), z=float(z))


def array3(vector: msgs.Vector3) -> np.ndarray:
    return np.array([vector.x, vector.y, vector.z], dtype=float)


def yaw_of(q: msgs.Quaternion) -> float:
    """Heading (rad, about world z) of a world <- body quaternion."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def quat_xyzw_of_matrix(r: np.ndarray) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w), w >= 0, of a rotation matrix."""
    r = np.asarray(r, dtype=float)
    trace = float(np.trace(r))
    # Shepperd's method: the largest of the four candidates keeps it well conditioned.
    k = int(np.argmax([trace, r[0, 0], r[1, 1], r[2, 2]]))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        w, x, y, z = (
            0.25 * s,
            (r[2, 1] - r[1, 2]) / s,
            (r[0, 2] - r[2, 0]) / s,
            (r[1, 0] - r[0, 1]) / s,
        )
    else:
        i, j, m = k - 1, k % 3, (k + 1) % 3
        s = 2.0 * math.sqrt(1.0 + r[i, i] - r[j, j] - r[m, m])
        v = [0.0, 0.0, 0.0]
        v[i] = 0.25 * s
        v[j] = (r[j, i] + r[i, j]) / s
        v[m] = (r[m, i] + r[i, m]) / s
        w, (x, y, z) = (r[m, j] - r[j, m]) / s, v
    if w < 0.0:
        w, x, y, z = -w, -x, -y, -z
    return float(x), float(y), float(z), float(w)


def _rotation(q: msgs.Quaternion, where: str):
    """Row tuples of the rotation of a wire quaternion; None for an unset (all-zero) one."""
    wxyz = np.array([q.w, q.x, q.y, q.z], dtype=float)
    if not np.any(wxyz):
        return None
    norm = float(np.linalg.norm(wxyz))
    if not (math.isfinite(norm) and norm > 1e-9):
        raise ValueError(f"{where}.orientation must be a finite, non-zero quaternion (x, y, z, w)")
    matrix = quat_wxyz_to_matrix(wxyz / norm)
    return tuple(tuple(float(v) for v in row) for row in matrix)


def primitive_to_msg(primitive) -> msgs.Primitive:
    """The message of a manta primitive (the inverse of :func:`primitive_from_msg`)."""
    x, y, z, w = quat_xyzw_of_matrix(primitive.rotation_matrix)
    item = msgs.Primitive(
        kind=_KIND_OF_NAME[primitive.kind],
        name=primitive.name,
        center=vec3(primitive.center),
        orientation=msgs.Quaternion(x=x, y=y, z=z, w=w),
    )
    if primitive.kind == "box":
        item.half_extents.CopyFrom(vec3(np.asarray(primitive.size, dtype=float) / 2.0))
    else:
        item.radius = float(primitive.radius)
    if primitive.kind in ("cylinder", "capsule"):
        item.half_length = float(primitive.length) / 2.0
    return item


def primitive_from_msg(item: msgs.Primitive, where: str = "primitive"):
    """A manta primitive from its message; ValueError naming the field (``where``.name, ...)."""
    if not item.name:
        raise ValueError(f"{where}.name must be a non-empty string")
    center = tuple(array3(item.center))
    rotation = _rotation(item.orientation, where)
    placement = {} if rotation is None else {"rotation": rotation}
    try:
        if item.kind == msgs.Primitive.BOX:
            return Box(item.name, center, tuple(2.0 * array3(item.half_extents)), **placement)
        if item.kind == msgs.Primitive.SPHERE:
            return Sphere(item.name, center, item.radius, **placement)
        if item.kind == msgs.Primitive.CYLINDER:
            return Cylinder(item.name, center, item.radius, 2.0 * item.half_length, **placement)
        if item.kind == msgs.Primitive.CAPSULE:
            return Capsule(item.name, center, item.radius, 2.0 * item.half_length, **placement)
    except ValueError as exc:
        raise ValueError(f"{where}: {exc}") from None
    raise ValueError(f"{where}.kind must be BOX, SPHERE, CYLINDER or CAPSULE, got {item.kind}")


def primitives_from_map_msg(message: msgs.Map) -> tuple:
    return tuple(
        primitive_from_msg(item, f"map.primitives[{i}]")
        for i, item in enumerate(message.primitives)
    )


def map_to_msg(world_map: Map, name: str = "") -> msgs.Map:
    out = msgs.Map(
        version=int(world_map.version),
        name=name,
        bounds_min=vec3(world_map.bounds.lo),
        bounds_max=vec3(world_map.bounds.hi),
    )
    out.primitives.extend(primitive_to_msg(p) for p in world_map.primitives)
    out.risks.extend(
        msgs.RiskRegion(name=r.name, bounds_min=vec3(r.lo), bounds_max=vec3(r.hi), sigma=r.sigma)
        for r in world_map.risks
    )
    return out


def map_from_msg(message: msgs.Map) -> Map:
    """A manta Map from its message; ValueError naming the bad field."""
    primitives = primitives_from_map_msg(message)
    names = [p.name for p in primitives]
    if len(set(names)) != len(names):
        raise ValueError("map.primitives names must be unique")
    lo, hi = array3(message.bounds_min), array3(message.bounds_max)
    if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(hi > lo)):
        raise ValueError(
            f"map.bounds_min {lo.tolist()} must lie below map.bounds_max {hi.tolist()} "
            "on every axis (finite, m)"
        )
    risks = []
    for i, r in enumerate(message.risks):
        try:
            risks.append(
                RiskRegion(r.name, array3(r.bounds_min), array3(r.bounds_max), float(r.sigma))
            )
        except ValueError as exc:
            raise ValueError(f"map.risks[{i}]: {exc}") from None
    if len({r.name for r in risks}) != len(risks):
        raise ValueError("map.risks names must be unique")
    return Map(
        bounds=Aabb(tuple(lo), tuple(hi)),
        primitives=primitives,
        version=int(message.version),
        risks=tuple(risks),
    )


def has_map(message: msgs.Map) -> bool:
    """Whether a (possibly unset) Map field carries a workspace."""
    lo, hi = array3(message.bounds_min), array3(message.bounds_max)
    return bool(np.any(hi > lo))


def plan_arrays(plan: msgs.Plan) -> tuple[np.ndarray, np.ndarray]:
    """(times (N,), reduced poses (N, 4) x, y, z, yaw) of a plan's points."""
    n = len(plan.points)
    times = np.fromiter((p.t for p in plan.points), float, n)
    poses = np.fromiter(
        (v for p in plan.points for v in (p.position.x, p.position.y, p.position.z, p.yaw)),
        float,
        4 * n,
    ).reshape(n, 4)
    return times, poses


def plan_joint_positions(plan: msgs.Plan) -> np.ndarray | None:
    """(N, J) arm joint positions of a plan's points, or None when its points carry none."""
    counts = {len(p.joint_positions) for p in plan.points}
    if not plan.points or counts == {0}:
        return None
    if len(counts) != 1:
        raise ValueError(
            f"plan {plan.plan_id}: points carry {sorted(counts)} joint positions; all must match"
        )
    return np.array([list(p.joint_positions) for p in plan.points], dtype=float)


def scene_of_map(world_map: Map, stamp_ns: int) -> msgs.SceneUpdate:
    """The map as a foxglove.SceneUpdate (what Foxglove draws; ``manta view`` reads it too)."""
    update = msgs.SceneUpdate()
    entity = update.entities.add(id=f"map_v{world_map.version}", frame_id="world")
    entity.timestamp.FromNanoseconds(stamp_ns)
    for primitive in world_map.primitives:
        x, y, z, w = quat_xyzw_of_matrix(primitive.rotation_matrix)
        if primitive.kind == "box":
            shape = entity.cubes.add()
            shape.size.x, shape.size.y, shape.size.z = (float(v) for v in primitive.size)
        elif primitive.kind == "sphere":
            shape = entity.spheres.add()
            shape.size.x = shape.size.y = shape.size.z = 2.0 * float(primitive.radius)
        else:
            # Foxglove has no capsule: its cylinder of the full length is the conservative stand-in.
            shape = entity.cylinders.add()
            shape.size.x = shape.size.y = 2.0 * float(primitive.radius)
            shape.size.z = float(primitive.length) + (
                2.0 * float(primitive.radius) if primitive.kind == "capsule" else 0.0
            )
        shape.pose.position.x, shape.pose.position.y, shape.pose.position.z = (
            float(v) for v in primitive.center
        )
        shape.pose.orientation.x, shape.pose.orientation.y = x, y
        shape.pose.orientation.z, shape.pose.orientation.w = z, w
        shape.color.r, shape.color.g, shape.color.b, shape.color.a = 0.55, 0.5, 0.45, 0.6
    return update


def monitor_decision_to_msg(decision, plan_id: int, repaired_plan_id: int = 0):
    """A ``manta.monitor.MonitorDecision`` as its message (duck-typed: this module stays
    below the algorithm layers)."""
    kind = msgs.MonitorDecision.Kind.Value(decision.decision.name)
    out = msgs.MonitorDecision(
        plan_id=int(plan_id),
        map_version=int(decision.map_version),
        decision=kind,
        closest_index=int(decision.k_c),
        chi=float("nan") if decision.chi is None else float(decision.chi),
        reason=decision.reason,
        repaired_plan_id=int(repaired_plan_id),
    )
    if decision.hold is not None:
        out.hold_position.CopyFrom(vec3(decision.hold.base[:3]))
        out.hold_yaw = float(decision.hold.base[3])
    if decision.recovery is not None:
        out.recovery_arm.extend(np.asarray(decision.recovery.arm, dtype=float).ravel().tolist())
    out.invalid_edges.extend(int(e) for e in decision.invalid_edges)
    out.unknown_edges.extend(int(e) for e in decision.unknown_edges)
    for stage, seconds in decision.timings.items():
        out.stage_times_s[stage] = float(seconds)
    return out

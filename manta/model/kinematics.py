"""Batched forward kinematics of the UVMS over B configurations at once (numpy, float64).

Configuration convention
    full q = (x, y, z, roll, pitch, yaw, q1, q2, q3, q4, q5), shape (B, 11): base position in
    the world frame (z up), base orientation as ZYX Euler angles, R = Rz(yaw) Ry(pitch) Rx(roll)
    (body FLU -> world), then the arm joints (rad, q5 in m). The reduced state of the passage
    layer is r = (x, y, z, yaw) with roll = pitch = 0 (``full_configuration``).

The chain is walked body by body (eight bodies, fixed transforms precomputed from the MJCF);
every step is a stacked (B, 3, 3) product, so the cost per configuration is a few hundred
flops and there is no Python loop over configurations.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from manta.model.description import JOINT_HINGE, JOINT_SLIDE, UVMSDescription

FULL_DIM = 11
ARM_DIM = 5
REDUCED_DIM = 4


def _as_batch(value, width: int, name: str) -> tuple[np.ndarray, bool]:
    array = np.asarray(value, dtype=float)
    single = array.ndim == 1
    if single:
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != width:
        raise ValueError(f"{name}: expected shape ({width},) or (B, {width}), got {array.shape}")
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{name}: values must be finite (got NaN or inf)")
    return array, single


def check_full_configuration(q) -> np.ndarray:
    """q as a (B, 11) float array; ValueError naming the shape or the non-finite value."""
    return _as_batch(q, FULL_DIM, "q")[0]


def full_configuration(r, q_arm) -> np.ndarray:
    """Full q (B, 11) from reduced states r = (x, y, z, yaw) (B, 4) or (4,) and arm joints
    q_arm (B, 5) or (5,) (broadcast against each other), roll = pitch = 0."""
    r, _ = _as_batch(r, REDUCED_DIM, "r")
    q_arm, _ = _as_batch(q_arm, ARM_DIM, "q_arm")
    count = max(len(r), len(q_arm))
    if len(r) not in (1, count) or len(q_arm) not in (1, count):
        raise ValueError(f"r and q_arm: batch sizes {len(r)} and {len(q_arm)} do not broadcast")
    q = np.zeros((count, FULL_DIM))
    q[:, 0:3] = r[:, 0:3]
    q[:, 5] = r[:, 3]
    q[:, 6:] = q_arm
    return q


def rotation_zyx(roll, pitch, yaw) -> np.ndarray:
    """R = Rz(yaw) Ry(pitch) Rx(roll) for arrays of angles, shape (..., 3, 3)."""
    cr, sr = np.cos(roll), np.sin(roll)
    cp, sp = np.cos(pitch), np.sin(pitch)
    cy, sy = np.cos(yaw), np.sin(yaw)
    rot = np.empty(np.shape(roll) + (3, 3))
    rot[..., 0, 0] = cy * cp
    rot[..., 0, 1] = cy * sp * sr - sy * cr
    rot[..., 0, 2] = cy * sp * cr + sy * sr
    rot[..., 1, 0] = sy * cp
    rot[..., 1, 1] = sy * sp * sr + cy * cr
    rot[..., 1, 2] = sy * sp * cr - cy * sr
    rot[..., 2, 0] = -sp
    rot[..., 2, 1] = cp * sr
    rot[..., 2, 2] = cp * cr
    return rot


def base_quaternion(q, order: str) -> np.ndarray:
    """Unit quaternion of the base orientation of q (B, 11), in ``order`` "wxyz" (MuJoCo qpos)
    or "xyzw" (Pinocchio configuration). The one place where the two conventions meet."""
    q = check_full_configuration(q)
    half_r, half_p, half_y = q[:, 3] / 2, q[:, 4] / 2, q[:, 5] / 2
    cr, sr = np.cos(half_r), np.sin(half_r)
    cp, sp = np.cos(half_p), np.sin(half_p)
    cy, sy = np.cos(half_y), np.sin(half_y)
    w = cy * cp * cr + sy * sp * sr
    x = cy * cp * sr - sy * sp * cr
    y = cy * sp * cr + sy * cp * sr
    z = sy * cp * cr - cy * sp * sr
    if order == "wxyz":
        return np.stack([w, x, y, z], axis=1)
    if order == "xyzw":
        return np.stack([x, y, z, w], axis=1)
    raise ValueError(f"order: must be 'wxyz' or 'xyzw', got {order!r}")


def mujoco_qpos(q) -> np.ndarray:
    """MuJoCo qpos (B, 12): position, quaternion (w, x, y, z), q1..q5."""
    q = check_full_configuration(q)
    return np.concatenate([q[:, 0:3], base_quaternion(q, "wxyz"), q[:, 6:]], axis=1)


def pinocchio_configuration(q) -> np.ndarray:
    """Pinocchio configuration (B, 12): position, quaternion (x, y, z, w), q1..q5."""
    q = check_full_configuration(q)
    return np.concatenate([q[:, 0:3], base_quaternion(q, "xyzw"), q[:, 6:]], axis=1)


def body_poses(desc: UVMSDescription, q) -> tuple[np.ndarray, np.ndarray]:
    """World poses of every body of the chain: positions (B, K, 3), rotations (B, K, 3, 3).

    One compiled pass (numba) over configurations and bodies: the planner calls this on
    batches of 50-300 configurations thousands of times per plan, where a stacked-numpy
    walk spends most of its time in per-body call overhead."""
    q = check_full_configuration(q)
    count, bodies = len(q), len(desc.body_names)
    positions = np.empty((count, bodies, 3))
    rotations = np.empty((count, bodies, 3, 3))
    _body_poses_kernel(
        np.ascontiguousarray(q),
        np.asarray(desc.body_parent, dtype=np.int64),
        np.ascontiguousarray(desc.body_pos, dtype=np.float64),
        np.ascontiguousarray(desc.body_rot, dtype=np.float64),
        np.asarray(desc.joint_kind, dtype=np.int64),
        np.ascontiguousarray(desc.joint_axis, dtype=np.float64),
        np.asarray(desc.joint_index, dtype=np.int64),
        JOINT_HINGE,
        JOINT_SLIDE,
        positions,
        rotations,
    )
    return positions, rotations


@numba.njit(cache=True)
def _body_poses_kernel(
    q, parent, body_pos, body_rot, joint_kind, joint_axis, joint_index, hinge, slide, pos, rot
):
    """``body_poses`` for every configuration: R_k = R_parent R_fixed,k [Rodrigues(a_k, q)],
    p_k = p_parent + R_parent t_k [+ R_k a_k q for a slide] (rotation_zyx at the base)."""
    local = np.empty((3, 3))
    joint = np.empty((3, 3))
    for b in range(q.shape[0]):
        cr, sr = math.cos(q[b, 3]), math.sin(q[b, 3])
        cp, sp = math.cos(q[b, 4]), math.sin(q[b, 4])
        cy, sy = math.cos(q[b, 5]), math.sin(q[b, 5])
        pos[b, 0, 0], pos[b, 0, 1], pos[b, 0, 2] = q[b, 0], q[b, 1], q[b, 2]
        rot[b, 0, 0, 0] = cy * cp
        rot[b, 0, 0, 1] = cy * sp * sr - sy * cr
        rot[b, 0, 0, 2] = cy * sp * cr + sy * sr
        rot[b, 0, 1, 0] = sy * cp
        rot[b, 0, 1, 1] = sy * sp * sr + cy * cr
        rot[b, 0, 1, 2] = sy * sp * cr - cy * sr
        rot[b, 0, 2, 0] = -sp
        rot[b, 0, 2, 1] = cp * sr
        rot[b, 0, 2, 2] = cp * cr
        for k in range(1, parent.shape[0]):
            m = parent[k]
            for i in range(3):
                acc = 0.0
                for j in range(3):
                    acc += rot[b, m, i, j] * body_pos[k, j]
                pos[b, k, i] = pos[b, m, i] + acc
                for j in range(3):
                    acc = 0.0
                    for n in range(3):
                        acc += rot[b, m, i, n] * body_rot[k, n, j]
                    local[i, j] = acc
            kind = joint_kind[k]
            if kind == hinge:
                x, y, z = joint_axis[k, 0], joint_axis[k, 1], joint_axis[k, 2]
                angle = q[b, 6 + joint_index[k]]
                c, s = math.cos(angle), math.sin(angle)
                t = 1.0 - c
                joint[0, 0] = c + x * x * t
                joint[0, 1] = x * y * t - z * s
                joint[0, 2] = x * z * t + y * s
                joint[1, 0] = y * x * t + z * s
                joint[1, 1] = c + y * y * t
                joint[1, 2] = y * z * t - x * s
                joint[2, 0] = z * x * t - y * s
                joint[2, 1] = z * y * t + x * s
                joint[2, 2] = c + z * z * t
                for i in range(3):
                    for j in range(3):
                        acc = 0.0
                        for n in range(3):
                            acc += local[i, n] * joint[n, j]
                        rot[b, k, i, j] = acc
            else:
                for i in range(3):
                    for j in range(3):
                        rot[b, k, i, j] = local[i, j]
                if kind == slide:
                    travel = q[b, 6 + joint_index[k]]
                    for i in range(3):
                        acc = 0.0
                        for j in range(3):
                            acc += local[i, j] * joint_axis[k, j] * travel
                        pos[b, k, i] += acc


CHUNK = 2048


def sphere_centres(desc: UVMSDescription, q) -> np.ndarray:
    """World centres c_i(q) of the conservative spheres, (B, S, 3) (paper eq. 3)."""
    q = check_full_configuration(q)
    centres = np.empty((len(q), len(desc.sphere_radii), 3))
    # chunks keep the per-body temporaries in cache: about 2x faster than one 10k batch
    for first in range(0, len(q), CHUNK):
        _sphere_centres_into(desc, q[first : first + CHUNK], centres[first : first + CHUNK])
    return centres


def _sphere_centres_into(desc: UVMSDescription, q: np.ndarray, centres: np.ndarray) -> None:
    positions, rotations = body_poses(desc, q)
    # spheres are stored body by body, so each body is one slice and one stacked product
    # (the 60 hull spheres cost a single (B, 60, 3) matmul)
    for body, first, last in _sphere_slices(desc):
        block = centres[:, first:last]
        np.matmul(desc.sphere_offsets[first:last], np.swapaxes(rotations[:, body], 1, 2), out=block)
        block += positions[:, body, None, :]


def _sphere_slices(desc: UVMSDescription) -> list[tuple[int, int, int]]:
    bodies = desc.sphere_body
    starts = np.flatnonzero(np.r_[True, bodies[1:] != bodies[:-1]])
    ends = np.r_[starts[1:], len(bodies)]
    if len(np.unique(bodies)) != len(starts):
        raise ValueError("sphere sites must be listed body by body in the MJCF")
    return [(int(bodies[s]), int(s), int(e)) for s, e in zip(starts, ends, strict=True)]


def tool_position(desc: UVMSDescription, q) -> np.ndarray:
    """World position p_e(q) of the ``tool`` site (jaw tip), (B, 3)."""
    positions, rotations = body_poses(desc, q)
    return positions[:, desc.tool_body] + rotations[:, desc.tool_body] @ desc.tool_offset


def arm_jacobian(desc: UVMSDescription, q, joints: tuple[int, ...] = (0, 1, 2)) -> np.ndarray:
    """Translational tool Jacobian d p_e / d (q1, q2, q3) in the world frame, (B, 3, 3).

    For a hinge with world axis a_i through the joint origin p_i the column is
    a_i x (p_e - p_i) (the LOCAL_WORLD_ALIGNED linear part); ``joints`` picks other columns.
    """
    return tool_and_arm_jacobian(desc, q, joints)[1]


def tool_and_arm_jacobian(
    desc: UVMSDescription, q, joints: tuple[int, ...] = (0, 1, 2)
) -> tuple[np.ndarray, np.ndarray]:
    """p_e(q) (B, 3) and ``arm_jacobian`` (B, 3, len(joints)) from one pass of the chain."""
    positions, rotations = body_poses(desc, q)
    tool = positions[:, desc.tool_body] + rotations[:, desc.tool_body] @ desc.tool_offset
    columns = []
    for j in joints:
        k = int(np.flatnonzero(desc.joint_index == j)[0])
        axis = rotations[:, k] @ desc.joint_axis[k]
        if desc.joint_kind[k] == JOINT_SLIDE:
            columns.append(axis)
        else:
            columns.append(np.cross(axis, tool - positions[:, k]))
    return tool, np.stack(columns, axis=2)


def env_clearance(desc: UVMSDescription, q, field) -> np.ndarray:
    """h_i(q) = d_c(c_i(q)) - rho_i, (B, S) (paper eq. env_clearance_def).

    ``field`` is any object with ``value(points (N, 3)) -> (N,)`` returning the conservative
    signed distance (the world layer's ESDF, or an analytic field)."""
    centres = sphere_centres(desc, q)
    count, spheres = centres.shape[:2]
    distance = np.asarray(field.value(centres.reshape(-1, 3)), dtype=float)
    if distance.shape != (count * spheres,):
        raise ValueError(f"field.value: expected shape ({count * spheres},), got {distance.shape}")
    return distance.reshape(count, spheres) - desc.sphere_radii


def pair_clearance(centres: np.ndarray, radii: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """h_ij = ||c_i - c_j|| - (rho_i + rho_j) for index pairs (P, 2), (B, P)."""
    delta = centres[:, pairs[:, 0]] - centres[:, pairs[:, 1]]
    return np.sqrt(np.einsum("bpi,bpi->bp", delta, delta)) - (
        radii[pairs[:, 0]] + radii[pairs[:, 1]]
    )


def transit_sphere_offsets(desc: UVMSDescription, q_arm) -> np.ndarray:
    """Sphere centres in the body frame for a fixed arm posture, (S, 3).

    With the arm held (the transit posture) the sphere set is rigid, so for lattice states
    r = (x, y, z, yaw): c_i = p + Rz(yaw) o_i (see ``centres_from_offsets``)."""
    q_arm = np.asarray(q_arm, dtype=float)
    if q_arm.shape != (ARM_DIM,):
        raise ValueError(f"q_arm: expected shape ({ARM_DIM},), got {q_arm.shape}")
    q = full_configuration(np.zeros(REDUCED_DIM), q_arm)
    return sphere_centres(desc, q)[0]


def centres_from_offsets(offsets: np.ndarray, r) -> np.ndarray:
    """c_i = p + Rz(yaw) o_i for reduced states r (B, 4) and body offsets (S, 3): (B, S, 3)."""
    r, _ = _as_batch(r, REDUCED_DIM, "r")
    c, s = np.cos(r[:, 3])[:, None], np.sin(r[:, 3])[:, None]
    centres = np.empty((len(r), len(offsets), 3))
    centres[..., 0] = r[:, 0, None] + c * offsets[:, 0] - s * offsets[:, 1]
    centres[..., 1] = r[:, 1, None] + s * offsets[:, 0] + c * offsets[:, 1]
    centres[..., 2] = r[:, 2, None] + offsets[:, 2]
    return centres

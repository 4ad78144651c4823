"""Reduced pose references with body-frame reference velocities, and the paper's evaluation set.

A :class:`Reference` is the tracking target of section "Learning-based
trajectory tracking policy via MC-PILCO": samples of
x_ref_t = [r_ref_t, nu_ref_t] with r = (x, y, z, psi) in the world frame (z up)
and nu = (u, v, w, r) in the body frame (FLU), at 50 Hz.

The evaluation set (:func:`evaluation_set`) holds one training reference and
40 unseen ones, ten per family (S-curves, gentle tube centrelines, vertical
tube motions, helices), each 30 s long and generated from a seed.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from manta.control.vehicle import CONTROL_PERIOD_S, wrap_angle

FAMILIES = ("s_curve", "gentle_tube", "vertical_tube", "helix")
FAMILY_TITLES = {
    "s_curve": "S-curve",
    "gentle_tube": "Gentle tube",
    "vertical_tube": "Vertical tube",
    "helix": "Helix tube",
}


@dataclass(frozen=True)
class ReferenceLimits:
    """What a BlueROV2 Heavy can follow; a reference beyond these is refused.

    Defaults sit below the vehicle's top speeds (about 1.5 m/s forward, 1 m/s
    vertical, facts/uvms_model.md), so a tracker keeps authority to correct.
    """

    max_horizontal_speed: float = 1.0  # m/s, |(u, v)|
    max_vertical_speed: float = 0.6  # m/s, |w|
    max_yaw_rate: float = 1.0  # rad/s, |r|


@dataclass(frozen=True)
class Reference:
    """A time-parameterised reduced pose reference at a fixed period.

    Attributes:
        pose: (N, 4) r_ref = (x, y, z, psi); psi is continuous (unwrapped).
        nu: (N, 4) body-frame (u, v, w, r)_ref.
        dt: sample period [s].
        name: identifier (family and seed).
        family: one of :data:`FAMILIES`, or "training" / "custom".
    """

    pose: np.ndarray
    nu: np.ndarray
    dt: float = CONTROL_PERIOD_S
    name: str = "reference"
    family: str = "custom"
    limits: ReferenceLimits = field(default_factory=ReferenceLimits, repr=False)

    def __post_init__(self):
        pose = np.asarray(self.pose, dtype=float)
        nu = np.asarray(self.nu, dtype=float)
        if pose.ndim != 2 or pose.shape[1] != 4 or pose.shape[0] < 2:
            raise ValueError(f"Reference.pose must have shape (N>=2, 4), got {pose.shape}")
        if nu.shape != pose.shape:
            raise ValueError(f"Reference.nu must have shape {pose.shape}, got {nu.shape}")
        if not 1e-4 <= self.dt <= 1.0:
            raise ValueError(f"Reference.dt must be in [1e-4, 1] s, got {self.dt}")
        for label, values in (("pose", pose), ("nu", nu)):
            bad = ~np.isfinite(values)
            if bad.any():
                row = int(np.argwhere(bad)[0, 0])
                raise ValueError(f"Reference.{label} has NaN/inf at sample {row}")
        horizontal = np.hypot(nu[:, 0], nu[:, 1]).max()
        lim = self.limits
        for label, value, bound in (
            ("horizontal speed |(u, v)|", horizontal, lim.max_horizontal_speed),
            ("vertical speed |w|", np.abs(nu[:, 2]).max(), lim.max_vertical_speed),
            ("yaw rate |r|", np.abs(nu[:, 3]).max(), lim.max_yaw_rate),
        ):
            if value > bound + 1e-9:
                raise ValueError(
                    f"Reference.nu {label} reaches {value:.3f}, allowed range is [0, {bound}]"
                )
        object.__setattr__(self, "pose", pose)
        object.__setattr__(self, "nu", nu)

    @property
    def n_samples(self) -> int:
        return self.pose.shape[0]

    @property
    def duration_s(self) -> float:
        return (self.n_samples - 1) * self.dt

    @property
    def times(self) -> np.ndarray:
        return np.arange(self.n_samples) * self.dt

    def truncated(self, duration_s: float) -> Reference:
        """The first ``duration_s`` seconds of this reference."""
        n = int(round(duration_s / self.dt)) + 1
        if not 2 <= n <= self.n_samples:
            raise ValueError(
                f"duration_s must be in [{self.dt}, {self.duration_s}] s, got {duration_s}"
            )
        return Reference(self.pose[:n], self.nu[:n], self.dt, self.name, self.family, self.limits)


def body_velocities(world_positions: np.ndarray, psi: np.ndarray, dt: float) -> np.ndarray:
    """Body-frame (u, v, w, r) from world positions and yaw sampled at ``dt``.

    Central differences in the world frame, rotated by R_z(-psi), as the
    policy and cost of the paper express velocities in the body frame.
    """
    world_velocity = np.gradient(world_positions, dt, axis=0)
    yaw_rate = np.gradient(np.unwrap(psi), dt)
    cos_psi, sin_psi = np.cos(psi), np.sin(psi)
    u = cos_psi * world_velocity[:, 0] + sin_psi * world_velocity[:, 1]
    v = -sin_psi * world_velocity[:, 0] + cos_psi * world_velocity[:, 1]
    return np.column_stack([u, v, world_velocity[:, 2], yaw_rate])


def from_waypoints(
    waypoints,
    speed: float = 0.3,
    dt: float = CONTROL_PERIOD_S,
    hold_s: float = 2.0,
    name: str = "plan",
    limits: ReferenceLimits | None = None,
) -> Reference:
    """A reference through reduced waypoints (x, y, z, psi), e.g. a plan's base path.

    Each segment takes its length divided by ``speed`` (yaw-only segments take
    their yaw change divided by half the yaw-rate limit); the path parameter
    follows a smoothstep in time on each segment, so the reference starts and
    ends each leg at rest, and the last pose is held for ``hold_s`` seconds
    (reach-and-hold).

    Args:
        waypoints: (K >= 2, 4) reduced poses [m, rad].
        speed: nominal cruise speed [m/s], in (0, limits.max_horizontal_speed].
        dt: sample period [s].
        hold_s: hold at the final pose [s], >= 0.
    """
    limits = limits or ReferenceLimits()
    points = np.asarray(waypoints, dtype=float)
    if points.ndim != 2 or points.shape[1] != 4 or points.shape[0] < 2:
        raise ValueError(f"waypoints must have shape (K>=2, 4), got {points.shape}")
    if not np.all(np.isfinite(points)):
        raise ValueError("waypoints must be finite (no NaN/inf)")
    if not 0.0 < speed <= limits.max_horizontal_speed:
        raise ValueError(f"speed must be in (0, {limits.max_horizontal_speed}] m/s, got {speed}")
    if hold_s < 0:
        raise ValueError(f"hold_s must be >= 0 s, got {hold_s}")
    psi = np.unwrap(points[:, 3])
    poses = [points[:1, :3]]
    yaws = [psi[:1]]
    for k in range(points.shape[0] - 1):
        length = np.linalg.norm(points[k + 1, :3] - points[k, :3])
        turn = abs(psi[k + 1] - psi[k])
        # smoothstep peaks at 1.5x the mean rate; keep that peak inside the limits.
        duration = max(1.5 * length / speed, 1.5 * turn / (0.5 * limits.max_yaw_rate), dt)
        n = max(int(np.ceil(duration / dt)), 1)
        s = np.arange(1, n + 1) / n
        s = s * s * (3.0 - 2.0 * s)
        poses.append(points[k, :3] + s[:, None] * (points[k + 1, :3] - points[k, :3]))
        yaws.append(psi[k] + s * (psi[k + 1] - psi[k]))
    n_hold = int(round(hold_s / dt))
    poses.append(np.repeat(points[-1:, :3], n_hold, axis=0))
    yaws.append(np.repeat(psi[-1:], n_hold))
    position = np.concatenate(poses)
    yaw = np.concatenate(yaws)
    nu = body_velocities(position, yaw, dt)
    return Reference(np.column_stack([position, yaw]), nu, dt, name, "custom", limits)


def _smooth_ramp(t: np.ndarray, ramp_s: float) -> np.ndarray:
    """Path parameter that starts at rest and reaches unit rate after ``ramp_s``."""
    tau = np.clip(t / ramp_s, 0.0, 1.0)
    # integral of the smoothstep speed profile 3 tau^2 - 2 tau^3
    ramp_part = ramp_s * (tau**3 - 0.5 * tau**4)
    return np.where(t < ramp_s, ramp_part, 0.5 * ramp_s + (t - ramp_s))


def _from_path(path_fn, duration_s, dt, ramp_s, heading="tangent", psi0=0.0, yaw_fn=None):
    t = np.arange(int(round(duration_s / dt)) + 1) * dt
    s = _smooth_ramp(t, ramp_s)
    position = path_fn(s)
    if heading == "tangent":
        tangent = np.gradient(position[:, :2], axis=0)
        # before the vehicle moves, face where the path is going
        moving = np.hypot(tangent[:, 0], tangent[:, 1]) > 1e-9
        first = np.argmax(moving)
        tangent[:first] = tangent[first]
        yaw = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
    else:
        yaw = psi0 + (yaw_fn(s) if yaw_fn is not None else 0.0 * s)
    position = position - position[0]
    return position, yaw, t


def _family_reference(family: str, rng: np.random.Generator, duration_s, dt, origin):
    ramp_s = 3.0
    if family == "s_curve":
        speed = rng.uniform(0.18, 0.26)
        amplitude = rng.uniform(0.6, 1.2)
        period_m = rng.uniform(3.0, 5.0)
        depth_rate = rng.uniform(-0.01, 0.01)

        def path(s):
            x = speed * s
            return np.column_stack(
                [x, amplitude * np.sin(2 * np.pi * x / period_m), depth_rate * s]
            )

        position, yaw, _ = _from_path(path, duration_s, dt, ramp_s)
    elif family == "gentle_tube":
        speed = rng.uniform(0.18, 0.25)
        a1, a2 = rng.uniform(0.2, 0.5), rng.uniform(0.1, 0.3)
        wavelength_y, wavelength_z = rng.uniform(5.0, 9.0), rng.uniform(6.0, 12.0)
        phase = rng.uniform(0, 2 * np.pi)

        def path(s):
            x = speed * s
            y = a1 * np.sin(2 * np.pi * x / wavelength_y + phase)
            z = a2 * np.sin(2 * np.pi * x / wavelength_z)
            return np.column_stack([x, y, z])

        position, yaw, _ = _from_path(path, duration_s, dt, ramp_s)
    elif family == "vertical_tube":
        rate = rng.uniform(0.06, 0.1) * rng.choice([-1.0, 1.0])
        drift = rng.uniform(0.01, 0.04, size=2) * rng.choice([-1.0, 1.0], size=2)
        wobble = rng.uniform(0.05, 0.15)
        psi0 = rng.uniform(-np.pi, np.pi)
        yaw_amp = rng.uniform(0.1, 0.3)

        def path(s):
            return np.column_stack(
                [
                    drift[0] * s + wobble * np.sin(0.3 * s),
                    drift[1] * s + wobble * (1 - np.cos(0.3 * s)),
                    rate * s,
                ]
            )

        position, yaw, _ = _from_path(
            path,
            duration_s,
            dt,
            ramp_s,
            heading="fixed",
            psi0=psi0,
            yaw_fn=lambda s: yaw_amp * np.sin(0.15 * s),
        )
    elif family == "helix":
        radius = rng.uniform(0.8, 1.4)
        speed = rng.uniform(0.18, 0.25)
        climb = rng.uniform(0.03, 0.06) * rng.choice([-1.0, 1.0])
        direction = rng.choice([-1.0, 1.0])

        def path(s):
            angle = direction * speed * s / radius
            return np.column_stack(
                [radius * np.sin(angle), direction * radius * (1 - np.cos(angle)), climb * s]
            )

        position, yaw, _ = _from_path(path, duration_s, dt, ramp_s)
    else:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    psi_start = yaw[0]
    # rotate the whole reference so it starts at the requested heading
    rotation = origin[3] - psi_start
    c, s_ = np.cos(rotation), np.sin(rotation)
    xy = position[:, :2] @ np.array([[c, s_], [-s_, c]])
    world = np.column_stack([xy, position[:, 2]]) + origin[:3]
    yaw = yaw + rotation
    return world, yaw


def family_reference(
    family: str,
    seed: int,
    duration_s: float = 30.0,
    dt: float = CONTROL_PERIOD_S,
    origin=(0.0, 0.0, -3.0, 0.0),
) -> Reference:
    """One reference of a family, generated from ``seed`` (same seed, same reference).

    Every reference starts at rest at ``origin`` (x, y, z, psi) and ramps up
    over 3 s, so a vehicle reset there starts on it.
    """
    if duration_s <= 0:
        raise ValueError(f"duration_s must be > 0 s, got {duration_s}")
    origin = np.asarray(origin, dtype=float)
    if origin.shape != (4,) or not np.all(np.isfinite(origin)):
        raise ValueError(f"origin must be 4 finite numbers (x, y, z, psi), got {origin}")
    rng = np.random.default_rng([seed, FAMILIES.index(family) if family in FAMILIES else 99])
    position, yaw = _family_reference(family, rng, duration_s, dt, origin)
    nu = body_velocities(position, yaw, dt)
    return Reference(np.column_stack([position, yaw]), nu, dt, f"{family}_{seed}", family)


def training_reference(
    duration_s: float = 30.0, dt: float = CONTROL_PERIOD_S, origin=(0.0, 0.0, -3.0, 0.0)
) -> Reference:
    """The training reference: an S-shaped passage that also changes depth and heading.

    It combines what the four families exercise (sway, heave, yaw, surge) so
    one learned policy meets each of them.
    """
    origin = np.asarray(origin, dtype=float)
    t = np.arange(int(round(duration_s / dt)) + 1) * dt
    s = _smooth_ramp(t, 3.0)
    x = 0.22 * s
    y = 0.8 * np.sin(2 * np.pi * x / 4.0)
    z = -0.25 * (1 - np.cos(2 * np.pi * s / duration_s))
    position = np.column_stack([x, y, z])
    tangent = np.gradient(position[:, :2], axis=0)
    first = np.argmax(np.hypot(tangent[:, 0], tangent[:, 1]) > 1e-9)
    tangent[:first] = tangent[first]
    yaw = np.unwrap(np.arctan2(tangent[:, 1], tangent[:, 0]))
    rotation = origin[3] - yaw[0]
    c, s_ = np.cos(rotation), np.sin(rotation)
    xy = position[:, :2] @ np.array([[c, s_], [-s_, c]])
    world = np.column_stack([xy, position[:, 2]]) + origin[:3]
    yaw = yaw + rotation
    nu = body_velocities(world, yaw, dt)
    return Reference(np.column_stack([world, yaw]), nu, dt, "training", "training")


def evaluation_set(
    seed: int = 0,
    per_family: int = 10,
    duration_s: float = 30.0,
    dt: float = CONTROL_PERIOD_S,
    origin=(0.0, 0.0, -3.0, 0.0),
) -> dict[str, list[Reference]]:
    """The unseen references, ``per_family`` of each of :data:`FAMILIES`.

    Reference ``k`` of a family uses seed ``1000 * (seed + 1) + k``, disjoint
    from the training reference.
    """
    if per_family < 1:
        raise ValueError(f"per_family must be >= 1, got {per_family}")
    return {
        family: [
            family_reference(family, 1000 * (seed + 1) + k, duration_s, dt, origin)
            for k in range(per_family)
        ]
        for family in FAMILIES
    }


def tracking_errors(reference: Reference, poses: np.ndarray) -> dict[str, np.ndarray]:
    """Per-sample errors of realised poses (N, 4) against the reference."""
    poses = np.asarray(poses, dtype=float)
    n = min(poses.shape[0], reference.n_samples)
    delta = poses[:n, :3] - reference.pose[:n, :3]
    return {
        "position": np.linalg.norm(delta, axis=1),
        "horizontal": np.linalg.norm(delta[:, :2], axis=1),
        "vertical": np.abs(delta[:, 2]),
        "yaw": np.abs(wrap_angle(poses[:n, 3] - reference.pose[:n, 3])),
    }


def reference_named(text: str, duration_s: float) -> Reference:
    """The reference a ``--reference`` value names: ``training`` or ``FAMILY:SEED``."""
    if text == "training":
        return training_reference(duration_s=duration_s)
    family, _, seed = text.partition(":")
    if family not in FAMILIES or not seed.lstrip("-").isdigit():
        raise ValueError(
            f"--reference must be 'training' or FAMILY:SEED with FAMILY in {FAMILIES}, got {text!r}"
        )
    return family_reference(family, int(seed), duration_s=duration_s)

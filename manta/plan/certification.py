"""Exact collision checking of the articulated UVMS against a map (Pinocchio + coal).

The sphere model is what planning optimises; this is what accepts a plan: the MJCF
collision geometry of the vehicle and arm against the map's primitives and the workspace
boundary (outside counts as occupied), plus the robot's own non-adjacent pairs.
``TrajectoryCertifier`` applies it to a whole base-arm trajectory (paper eq.
certification_refined): samples and interpolated configurations at the check step, with
the conservative clearance floor delta_cert.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from manta.model import UVMS, kinematics
from manta.world.collision import geometry_objects
from manta.world.map import Map


class SceneCollisionChecker:
    """Robot-world and robot-self exact checks at one map version.

    Not thread safe: it owns its Pinocchio data; make one per thread or process.
    """

    def __init__(self, uvms: UVMS, map_: Map):
        robot = uvms.exact_checker()
        self.map_version = map_.version
        self.model, self.data = robot.model, robot.model.createData()
        self.geometry = robot.geometry.copy()  # carries the robot's self pairs already
        n_self = len(self.geometry.collisionPairs)
        n_robot = self.geometry.ngeoms
        for obj in geometry_objects(map_):
            self.geometry.addGeometryObject(obj)
        for a in range(n_robot):
            for b in range(n_robot, self.geometry.ngeoms):
                self.geometry.addCollisionPair(pin.CollisionPair(a, b))
        self.geometry_data = pin.GeometryData(self.geometry)
        self._is_self = np.arange(len(self.geometry.collisionPairs)) < n_self

    def in_collision(self, q) -> np.ndarray:
        """True where the configuration touches the map, the boundary or itself, (B,)."""
        out = []
        for config in kinematics.pinocchio_configuration(q):
            out.append(
                pin.computeCollisions(
                    self.model, self.data, self.geometry, self.geometry_data, config, True
                )
            )
        return np.array(out, dtype=bool)

    def clearance(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Minimum exact distance to the world and to itself per configuration, (B,), (B,).

        Negative where shapes penetrate (coal's signed distance for primitives)."""
        world, own = [], []
        for config in kinematics.pinocchio_configuration(q):
            pin.computeDistances(self.model, self.data, self.geometry, self.geometry_data, config)
            d = np.array([r.min_distance for r in self.geometry_data.distanceResults])
            own.append(d[self._is_self].min(initial=np.inf))
            world.append(d[~self._is_self].min(initial=np.inf))
        return np.array(world), np.array(own)


class CertStatus(enum.Enum):
    CERTIFIED = "certified"
    COLLISION = "collision"
    LOW_CLEARANCE = "low_clearance"
    MAP_VERSION = "map_version_changed"


@dataclass(frozen=True)
class Certificate:
    """Outcome of ``TrajectoryCertifier.certify`` (paper eq. certification_refined).

    ``min_clearance`` is the minimum conservative sphere clearance min_i h_i over every
    checked configuration (contact-link spheres left out); ``first_failure`` the checked
    configuration index of the first violation (-1 when certified)."""

    status: CertStatus
    reason: str
    min_clearance: float
    checked: int
    first_failure: int = -1

    @property
    def ok(self) -> bool:
        return self.status is CertStatus.CERTIFIED


def densify(q: np.ndarray, centres: np.ndarray, step: float) -> np.ndarray:
    """Configurations (K, 11) at every sample and between consecutive samples, linearly
    interpolated so that no sphere centre moves more than ``step`` metres between two
    checked configurations (measured on the samples' sphere centres (N+1, S, 3))."""
    move = np.linalg.norm(np.diff(centres, axis=0), axis=2).max(axis=1)
    counts = np.maximum(1, np.ceil(move / step).astype(int))
    seg = np.repeat(np.arange(len(counts)), counts)
    frac = np.concatenate([np.arange(c) / c for c in counts])
    out = q[seg] + frac[:, None] * (q[seg + 1] - q[seg])
    return np.vstack([out, q[-1:]])


class TrajectoryCertifier:
    """Cert^eta of a base-arm trajectory on one map version.

    Exact: every checked configuration collision free against the map, the workspace
    boundary and itself (Pinocchio + coal through a Naive broad-phase manager, which
    agrees with the pair list and is ~5x faster, see facts/planning_tools.md).
    Conservative: min_i h_i >= delta_cert on the ESDF over the spheres, the spheres of
    ``contact_links`` (none by default; the jaws for a contact target) excepted: those
    only need exactness.
    """

    def __init__(
        self,
        uvms: UVMS,
        map_: Map,
        field,
        delta_cert: float = 0.01,
        check_step: float = 0.035,
        contact_links: tuple[str, ...] = (),
    ):
        if field.map.version != map_.version:
            raise ValueError(
                f"field: map version {field.map.version} differs from map_ {map_.version}"
            )
        self.uvms, self.field = uvms, field
        self.delta_cert, self.check_step = float(delta_cert), float(check_step)
        self.scene = SceneCollisionChecker(uvms, map_)
        scene = self.scene
        self.manager = pin.BroadPhaseManager_NaiveCollisionManager(
            scene.model, scene.geometry, scene.geometry_data
        )
        self.keep = ~np.isin(np.asarray(uvms.sphere_links), contact_links)
        self.map_version = map_.version

    def collides(self, q) -> np.ndarray:
        """Broad-phase exact collision per configuration (B,)."""
        s = self.scene
        return np.array(
            [
                pin.computeCollisions(s.model, s.data, self.manager, c, True)
                for c in kinematics.pinocchio_configuration(q)
            ],
            dtype=bool,
        )

    def certify(self, q: np.ndarray, map_version: int | None = None) -> Certificate:
        """Certify the sampled trajectory q (N+1, 11) and its interpolation."""
        if map_version is not None and map_version != self.map_version:
            return Certificate(
                CertStatus.MAP_VERSION,
                f"plan is for map version {map_version}, the checker holds {self.map_version}",
                float("nan"),
                0,
            )
        q = kinematics.check_full_configuration(q)
        centres = self.uvms.sphere_centres(q)
        dense = densify(q, centres, self.check_step) if len(q) > 1 else q
        h = self.uvms.env_clearance(dense, self.field)[:, self.keep].min(axis=1)
        min_h = float(h.min())
        low = np.flatnonzero(h < self.delta_cert)
        if len(low):
            return Certificate(
                CertStatus.LOW_CLEARANCE,
                f"conservative clearance {h[low[0]]:.4f} m < delta_cert = {self.delta_cert} m "
                f"at checked configuration {low[0]} of {len(dense)}",
                min_h,
                len(dense),
                int(low[0]),
            )
        hits = self.collides(dense)
        if hits.any():
            k = int(np.argmax(hits))
            return Certificate(
                CertStatus.COLLISION,
                f"exact collision (map, boundary or self) at checked configuration {k} of "
                f"{len(dense)}",
                min_h,
                len(dense),
                k,
            )
        return Certificate(CertStatus.CERTIFIED, "certified", min_h, len(dense))

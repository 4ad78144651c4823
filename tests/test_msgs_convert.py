"""Maps, primitives and plans through their wire messages and back."""

from __future__ import annotations

import math

import numpy as np
import pytest

from manta import msgs
from manta.model.frames import quat_wxyz_to_matrix
from manta.msgs_convert import (
    has_map,
    map_from_msg,
    map_to_msg,
    plan_arrays,
    plan_joint_positions,
    primitive_from_msg,
    quat_xyzw_of_matrix,
    scene_of_map,
    vec3,
    yaw_of,
)
from manta.world.map import Map, RiskRegion
from manta.world.primitives import Aabb, Box, Capsule, Cylinder, Sphere


def every_kind_map() -> Map:
    return Map(
        bounds=Aabb((-5.0, -4.0, -6.0), (5.0, 4.0, 0.5)),
        primitives=(
            Box.from_yaw("crate", (1.0, 2.0, -3.0), (0.5, 1.0, 2.0), 0.7),
            Sphere("rock", (-1.0, 0.5, -2.0), 0.4),
            Cylinder.from_axis("pipe", (0.0, -2.0, -1.0), (1.0, 0.0, 1.0), 0.2, 1.5),
            Capsule.from_axis("hose", (2.0, -1.0, -4.0), (0.0, 1.0, 0.3), 0.1, 2.0),
        ),
        version=7,
    )


def test_map_round_trips_through_its_message_with_every_primitive_kind():
    world = every_kind_map()
    back = map_from_msg(msgs.Map.FromString(map_to_msg(world, "tank").SerializeToString()))
    assert back.version == 7 and back.bounds == world.bounds and back.names == world.names
    points = np.random.default_rng(3).uniform(-5, 5, size=(200, 3))
    for original, copy in zip(world.primitives, back.primitives, strict=True):
        assert type(copy) is type(original)
        assert copy.rotation_matrix == pytest.approx(original.rotation_matrix, abs=1e-12)
        assert copy.signed_distance(points) == pytest.approx(
            original.signed_distance(points), abs=1e-9
        )


def test_quaternion_of_matrix_inverts_the_frames_conversion_near_every_branch():
    rng = np.random.default_rng(5)
    # Rotations by near pi about each axis exercise Shepperd's non-trace branches.
    axes = [np.eye(3)[k] for k in range(3)] + list(rng.normal(size=(20, 3)))
    for axis in axes:
        axis = axis / np.linalg.norm(axis)
        for angle in (0.1, 1.5, math.pi - 1e-3):
            half = 0.5 * angle
            wxyz = np.r_[math.cos(half), math.sin(half) * axis]
            x, y, z, w = quat_xyzw_of_matrix(quat_wxyz_to_matrix(wxyz))
            assert w >= 0.0
            assert np.array([w, x, y, z]) == pytest.approx(wxyz, abs=1e-9)


def test_unset_orientation_is_identity_and_a_bad_one_is_named():
    item = msgs.Primitive(kind=msgs.Primitive.SPHERE, name="s", radius=0.3)
    assert primitive_from_msg(item).rotation_matrix == pytest.approx(np.eye(3))
    item.orientation.x = math.nan
    with pytest.raises(ValueError, match=r"rock\.orientation"):
        primitive_from_msg(item, "rock")


def test_bad_primitive_fields_are_named_with_their_index():
    message = map_to_msg(every_kind_map())
    message.primitives[2].radius = -1.0
    with pytest.raises(ValueError, match=r"map\.primitives\[2\].*radius"):
        map_from_msg(message)
    message = map_to_msg(every_kind_map())
    message.primitives[1].name = ""
    with pytest.raises(ValueError, match=r"map\.primitives\[1\]\.name"):
        map_from_msg(message)
    message.primitives[1].name = "x"
    message.primitives[1].kind = msgs.Primitive.UNKNOWN
    with pytest.raises(ValueError, match=r"map\.primitives\[1\]\.kind"):
        map_from_msg(message)


def test_map_without_workspace_is_refused_naming_the_bounds():
    message = msgs.Map(version=1)
    assert not has_map(message)
    with pytest.raises(ValueError, match="bounds_min"):
        map_from_msg(message)
    assert has_map(map_to_msg(every_kind_map()))


def test_scene_of_map_draws_each_primitive_with_its_pose():
    world = every_kind_map()
    scene = scene_of_map(world, 123)
    entity = scene.entities[0]
    assert entity.id == "map_v7" and entity.frame_id == "world"
    assert (len(entity.cubes), len(entity.spheres), len(entity.cylinders)) == (1, 1, 2)
    assert entity.cubes[0].size.y == pytest.approx(1.0)
    assert entity.spheres[0].size.x == pytest.approx(0.8)
    # The capsule's cylinder covers its end caps.
    assert entity.cylinders[1].size.z == pytest.approx(2.2)
    assert entity.cubes[0].pose.position.z == pytest.approx(-3.0)


def test_plan_arrays_and_joints_follow_the_points():
    plan = msgs.Plan(plan_id=4)
    for k in range(3):
        plan.points.add(t=0.5 * k, position=vec3((k, 2 * k, -1.0)), yaw=0.1 * k)
        plan.points[-1].joint_positions.extend([0.1 * k] * 5)
    times, poses = plan_arrays(plan)
    assert times.tolist() == [0.0, 0.5, 1.0]
    assert poses[2].tolist() == pytest.approx([2.0, 4.0, -1.0, 0.2])
    assert plan_joint_positions(plan).shape == (3, 5)
    plan.points[1].joint_positions.pop()
    with pytest.raises(ValueError, match="joint positions"):
        plan_joint_positions(plan)
    assert plan_joint_positions(msgs.Plan()) is None


def test_yaw_of_reads_the_heading_of_a_yawed_quaternion():
    half = 0.5 * 2.5
    q = msgs.Quaternion(w=math.cos(half), z=math.sin(half))
    assert yaw_of(q) == pytest.approx(2.5)


def test_risk_regions_round_trip_through_the_map_message():
    world = Map(
        Aabb((0, 0, 0), (4, 4, 4)),
        (Sphere("rock", (1, 1, 1), 0.3),),
        2,
        (RiskRegion("silt", (1.0, 1.0, 0.0), (2.0, 3.0, 4.0), 0.2),),
    )
    back = map_from_msg(msgs.Map.FromString(map_to_msg(world).SerializeToString()))
    assert back == world
    bad = map_to_msg(world)
    bad.risks[0].sigma = -1.0
    with pytest.raises(ValueError, match=r"map.risks\[0\]"):
        map_from_msg(bad)

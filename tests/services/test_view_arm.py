"""``manta view`` of a run whose states carry the arm's joints and whose plan is MANTA's."""

from __future__ import annotations

import argparse
import time

import numpy as np

from manta import msgs
from manta.cli import view
from manta.keys import Keys
from manta.model import load_uvms
from services.recorder import Recorder, RecorderConfig
from services.session import Service

from .conftest import rrd_entities


def test_arm_sphere_frames_move_with_the_joints_and_keep_the_hull_still():
    uvms = load_uvms()
    joints = np.vstack([uvms.transit_posture, uvms.transit_posture + [0.5, -0.3, 0.2, 0.0, 0.0]])
    arm, arm_radii, hull, hull_radii = view.arm_sphere_frames(joints)
    assert arm.shape[0] == 2 and arm.shape[1] == len(arm_radii) > 0
    assert len(hull) == len(hull_radii) and len(hull) + len(arm_radii) == len(uvms.sphere_radii)
    # At the transit posture, body frame = the model's transit offsets.
    q = uvms.full_configuration(np.zeros(4), uvms.transit_posture)
    on_arm = np.asarray(uvms.sphere_links) != "base"
    np.testing.assert_allclose(arm[0], uvms.sphere_centres(q)[0][on_arm], atol=1e-12)
    assert np.max(np.linalg.norm(arm[1] - arm[0], axis=1)) > 0.05


def test_view_draws_the_recorded_arm_moving_and_the_plan_with_its_corridor(
    hub, peer_profile, wait_until, tmp_path
):
    keys = Keys("view1")
    out = tmp_path / "run.mcap"
    uvms = load_uvms()
    with (
        Service("recorder", peer_profile, keys) as rec_service,
        Service("talker", peer_profile, keys) as talker,
    ):
        recorder = Recorder(rec_service, RecorderConfig(out=str(out), flush_period_s=0.05))
        states = talker.publisher(keys.vehicle_state, msgs.VehicleState)
        plans = talker.publisher(keys.plan_active, msgs.Plan)
        corridors = talker.publisher(keys.plan_corridor, msgs.Corridor)
        assert wait_until(lambda: states._publisher.matching_status.matching, timeout_s=5.0)
        plan = msgs.Plan(plan_id=3, planner="manta")
        corridor = msgs.Corridor(plan_id=3)
        for k in range(5):
            point = plan.points.add(t=float(k), position=msgs.Vector3(x=0.2 * k, z=-2.0))
            point.joint_positions.extend(uvms.transit_posture - [0.1 * k, 0, 0, 0, 0])
            corridor.centers.add(x=0.2 * k, z=-2.0)
            corridor.radii.append(0.5 + 0.1 * k)
        plans.put(plan)
        corridors.put(corridor)
        for k in range(30):
            q = uvms.transit_posture - [0.02 * k, 0.01 * k, 0, 0, 0]
            state = msgs.VehicleState(
                header=talker.next_header(),
                position=msgs.Vector3(x=0.01 * k, z=-2.0),
                orientation=msgs.Quaternion(w=1.0),
                joints_valid=True,
            )
            state.joint_positions.extend(q.tolist())
            states.put(state)
            time.sleep(0.02)
        assert wait_until(
            lambda: (
                recorder.drain() >= 0
                and recorder.stats.written_by_key.get(keys.vehicle_state, 0) == 30
                and keys.plan_corridor in recorder.stats.written_by_key
            ),
            timeout_s=10.0,
        )
        recorder.finish()
    rrd = tmp_path / "run.rrd"
    assert view.run(argparse.Namespace(recording=str(out), save=str(rrd))) == 0
    entities = rrd_entities(rrd)
    assert "Ellipsoids3D:centers" in entities["/world/vehicle/arm"]
    assert "Ellipsoids3D:centers" in entities["/world/vehicle/spheres"]
    assert "Ellipsoids3D:centers" in entities["/world/plans/3/terminal_arm"]
    assert "LineStrips3D" in entities["/world/plans/3"]
    assert "LineStrips3D" in entities["/world/corridors/3"]
    assert "Points3D:radii" in entities["/world/corridors/3/free"]

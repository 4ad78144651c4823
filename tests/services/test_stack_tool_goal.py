"""The sim stack with a tool target: MANTA plans base and arm, the controller flies and drives both.

The sim profile with ``--tool-goal`` instead of its base ``--goal``: the planner
answers with the certified MANTA plan (arm joints in its points), the
controller tracks the base with the PD law and, over Reach (``--command-arm``),
drives the simulated Alpha 5 along the plan's joints; ``manta view`` draws the
arm moving and the plan's terminal posture.
"""

from __future__ import annotations

import argparse
import signal
import subprocess
import sys
import threading

import numpy as np
import pytest
import zenoh

from manta import msgs
from manta import msgs_convert as convert
from manta.cli import view
from manta.keys import Keys
from services.session import ZenohProfile
from tests.services.conftest import wait_until
from tests.services.test_stack_sim import rrd_entities, sim_profile_for_test

pytestmark = pytest.mark.slow

TOOL_GOAL = (2.0, 1.0, -3.3)


def test_tool_goal_mission_plans_with_manta_and_moves_base_and_arm_there(tmp_path):
    profile, hub = sim_profile_for_test(tmp_path)
    text = profile.read_text()
    assert '"--goal", "2.0,1.0,-3.0,0.5"' in text and '"--command-arm"' in text
    profile.write_text(
        text.replace('"--goal", "2.0,1.0,-3.0,0.5"', '"--tool-goal", "2.0,1.0,-3.3"')
    )
    keys = Keys("simtest")
    process = subprocess.Popen(
        [sys.executable, "-m", "services.supervisor", "--profile", str(profile)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    session = zenoh.open(ZenohProfile(connect=(hub,)).to_config())
    lock = threading.Lock()
    seen: dict[str, list] = {"state": [], "plan": []}

    def keep(kind, cls):
        def on_sample(sample) -> None:
            with lock:
                seen[kind].append(cls.FromString(sample.payload.to_bytes()))

        return on_sample

    subs = [
        session.declare_subscriber(keys.vehicle_state, keep("state", msgs.VehicleState)),
        session.declare_subscriber(keys.plan_active, keep("plan", msgs.Plan)),
    ]
    try:
        assert wait_until(lambda: seen["plan"], timeout_s=120.0, period_s=0.5)
        plan = seen["plan"][0]
        assert plan.planner == "manta" and plan.metrics.certified
        assert plan.metrics.tool_error < 0.10
        _, poses = convert.plan_arrays(plan)
        joints = convert.plan_joint_positions(plan)

        def arrived() -> bool:
            with lock:
                state = seen["state"][-1] if seen["state"] else None
            if state is None or not state.joints_valid:
                return False
            base = np.linalg.norm(convert.array3(state.position) - poses[-1, :3])
            arm = np.max(np.abs(np.array(state.joint_positions[:3]) - joints[-1, :3]))
            return base < 0.3 and arm < 0.1

        assert wait_until(arrived, timeout_s=plan.points[-1].t + 60.0, period_s=0.5)
    finally:
        for sub in subs:
            sub.undeclare()
        session.close()
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=40)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait(timeout=10)
    recording = sorted((tmp_path / "recordings").glob("*.mcap"))[-1]
    out = tmp_path / "run.rrd"
    assert view.run(argparse.Namespace(recording=str(recording), save=str(out))) == 0
    entities = rrd_entities(out)
    assert "Ellipsoids3D:centers" in entities["/world/vehicle/arm"]
    assert "Ellipsoids3D:centers" in entities[f"/world/plans/{plan.plan_id}/terminal_arm"]
    assert "Points3D:radii" in entities[f"/world/corridors/{plan.plan_id}/free"]

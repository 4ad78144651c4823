"""One session against real ArduSub SITL, run by test_ardusub_sitl.py inside ``unshare -n``.

Starts ``ardusub`` (vectored_6dof, ``--speedup``), a Zenoh hub, the controller
exactly as a profile runs it (``python -m services.controller --arm STABILIZE``),
and a second GCS on SITL's SERIAL1. The GCS removes the disarm button before the
estimate is valid (ArduSub then refuses to arm: "Must assign a disarm or
arm_toggle button"), and puts it back once the controller has reported the
refusal. Then it flies a short plan, and disarms through ``vehicle/request``.
Prints one JSON object with what was seen; the test judges it.

Usage: python sitl_session.py ARDUSUB_DIR WORK_DIR SPEEDUP
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

import zenoh  # noqa: E402
from foxglove_schemas_protobuf.Log_pb2 import Log  # noqa: E402
from pymavlink import mavutil  # noqa: E402

from manta import msgs  # noqa: E402
from manta.keys import Keys  # noqa: E402
from services.session import ZenohProfile  # noqa: E402

HUB = "tcp/127.0.0.1:7447"


def main(ardusub: Path, work: Path, speedup: float) -> dict:
    out: dict = {"states": 0, "logs": []}
    sitl = subprocess.Popen(
        [
            str(ardusub / "ardusub"), "--model", "vectored_6dof", "--speedup", str(speedup),
            "--defaults",
            ",".join(str(ardusub / p) for p in
                     ("sub-6dof.parm", "no_rc_receiver.parm", "no_float_trap.parm")),
            "-I0", "--home", "33.810313,-118.393867,0,185", "-w",
        ],
        cwd=work, stdout=open(work / "sitl.log", "wb"), stderr=subprocess.STDOUT,
    )  # fmt: skip
    hub = zenoh.open(ZenohProfile.hub(HUB).to_config())
    keys = Keys("sitl")
    states: list[tuple[float, msgs.VehicleState]] = []
    logs: list[str] = []
    hub.declare_subscriber(
        keys.vehicle_state,
        lambda s: states.append(
            (time.monotonic(), msgs.VehicleState.FromString(s.payload.to_bytes()))
        ),
    )
    commands: list[msgs.ControlCommand] = []
    hub.declare_subscriber(
        keys.vehicle_cmd,
        lambda s: commands.append(msgs.ControlCommand.FromString(s.payload.to_bytes())),
    )
    hub.declare_subscriber(
        keys.log("controller"), lambda s: logs.append(Log.FromString(s.payload.to_bytes()).message)
    )
    controller = None
    gcs = None
    t0 = time.monotonic()
    try:
        time.sleep(0.5)
        controller = subprocess.Popen(
            [sys.executable, "-m", "services.controller", "--vehicle", "sitl",
             "--zenoh-connect", HUB, "--mavlink", "tcp:127.0.0.1:5760", "--arm", "STABILIZE"],
            cwd=ROOT, stdout=open(work / "controller.log", "wb"), stderr=subprocess.STDOUT,
        )  # fmt: skip

        def wait(predicate, timeout):
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline:
                if predicate():
                    return True
                time.sleep(0.05)
            return predicate()

        # SERIAL1 opens once SITL has booted (after the controller's connection on SERIAL0).
        deadline = time.monotonic() + 30
        while gcs is None and time.monotonic() < deadline:
            try:
                gcs = mavutil.mavlink_connection("tcp:127.0.0.1:5762", source_system=250, retries=0)
            except OSError:
                time.sleep(0.2)
        gcs.wait_heartbeat(timeout=10)
        gcs.mav.param_set_send(1, 1, b"BTN4_FUNCTION", 0, mavutil.mavlink.MAV_PARAM_TYPE_INT8)
        value = gcs.recv_match(
            type="PARAM_VALUE", condition="PARAM_VALUE.param_id=='BTN4_FUNCTION'",
            blocking=True, timeout=10,
        )  # fmt: skip
        out["button_removed"] = value is not None and value.param_value == 0
        # The estimate comes (LOCAL_POSITION_NED ~40 s simulated); the arm is refused.
        out["refused_seen"] = wait(lambda: any(x.startswith("arm refused") for x in logs), 120)
        out["estimate_valid_at"] = next((at - t0 for at, s in states if s.estimate_valid), None)
        gcs.mav.param_set_send(1, 1, b"BTN4_FUNCTION", 4, mavutil.mavlink.MAV_PARAM_TYPE_INT8)
        out["armed"] = wait(lambda: states and states[-1][1].armed, 30)
        out["armed_at"] = next((at - t0 for at, s in states if s.armed), None)
        out["armed_while_invalid"] = sum(1 for _, s in states if s.armed and not s.estimate_valid)
        invalid = {s.header.stamp_ns for _, s in states if not s.estimate_valid}
        early = [c for c in commands if c.state_stamp_ns in invalid]
        out["commands_while_invalid"] = len(early)
        out["non_neutral_while_invalid"] = sum(1 for c in early if any(c.channels))
        # A short plan: 1 m forward (world x) and back to the vehicle's depth, in 8 s.
        start = states[-1][1].position
        plan = msgs.Plan(plan_id=1, planner="test")
        for t, dx in ((0.0, 0.0), (8.0, 1.0), (12.0, 1.0)):
            plan.points.add(
                t=t, position=msgs.Vector3(x=start.x + dx, y=start.y, z=start.z), yaw=0.0
            )
        publisher = hub.declare_publisher(keys.plan_active)
        goal = (start.x + 1.0, start.y, start.z)
        for _ in range(3):
            payload, encoding = msgs.encode(plan)
            publisher.put(payload, encoding=encoding)
            time.sleep(0.2)

        def distance() -> float:
            p = states[-1][1].position
            return ((p.x - goal[0]) ** 2 + (p.y - goal[1]) ** 2 + (p.z - goal[2]) ** 2) ** 0.5

        out["reached"] = wait(lambda: distance() < 0.5, 60)
        out["distance"] = distance()
        # An operator DISARM: it stays disarmed.
        payload, encoding = msgs.encode(msgs.VehicleRequest(action=msgs.VehicleRequest.DISARM))
        replies = list(hub.get(keys.vehicle_request, payload=payload, encoding=encoding, timeout=8))
        reply = msgs.decode(replies[0].ok.payload.to_bytes(), str(replies[0].ok.encoding))
        out["disarm_ok"] = reply.ok and not reply.armed
        after = time.monotonic()
        time.sleep(3.0)
        out["rearmed_after_disarm"] = any(s.armed for at, s in states if at > after)
        out["authority"] = states[-1][1].authority
        out["controller_alive"] = controller.poll() is None
    finally:
        out["states"] = len(states)
        out["logs"] = [x for x in logs if "EKF3" not in x][-40:]
        for proc in (controller, sitl):
            if proc is not None and proc.poll() is None:
                proc.terminate()
                try:
                    proc.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    proc.kill()
        if gcs is not None:
            gcs.close()
        hub.close()
    return out


if __name__ == "__main__":
    result = main(Path(sys.argv[1]), Path(sys.argv[2]), float(sys.argv[3]))
    threading.Timer(5.0, lambda: os._exit(0)).start()  # a lingering Zenoh thread must not hang
    print("RESULT " + json.dumps(result), flush=True)

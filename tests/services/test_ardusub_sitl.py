"""The controller, unchanged, against real ArduSub SITL (../shared/reference/ardusub):
it waits for a valid estimate (no arm and only neutral sticks before), reports a
refused arm with ArduSub's reason and retries, arms, flies a short plan to within
0.5 m, and stays disarmed after a DISARM (issue 17, defects 1, 13, 14).

SITL binds 0.0.0.0, so it runs inside a private network namespace (``unshare -n``)
with every client of the test (tests/services/sitl_session.py); skipped without
the binary, without root, or where ``unshare`` is not allowed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
ARDUSUB = Path(os.environ.get("MANTA_ARDUSUB_DIR", ROOT.parent / "shared/reference/ardusub"))
SPEEDUP = 4  # LOCAL_POSITION_NED comes ~40 s simulated after boot: ~10 s at x4


def _namespace_available() -> str:
    if not (ARDUSUB / "ardusub").is_file():
        return f"no ArduSub SITL binary at {ARDUSUB / 'ardusub'}"
    if os.geteuid() != 0:
        return "needs root for a private network namespace (unshare -n)"
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "needs unshare and ip"
    probe = subprocess.run(["unshare", "-n", "true"], capture_output=True, timeout=10, check=False)
    if probe.returncode != 0:
        return f"unshare -n is not allowed here: {probe.stderr.decode(errors='replace')}"
    return ""


pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(bool(_namespace_available()), reason=_namespace_available() or "ok"),
]


def test_controller_against_real_ardusub_waits_arms_reports_refusal_flies_and_stays_disarmed(
    tmp_path,
):
    script = Path(__file__).with_name("sitl_session.py")
    command = f"ip link set lo up && exec {sys.executable} {script} {ARDUSUB} {tmp_path} {SPEEDUP}"
    run = subprocess.run(
        ["unshare", "-n", "bash", "-c", command],
        capture_output=True,
        text=True,
        timeout=240,
        check=False,
    )
    lines = [line for line in run.stdout.splitlines() if line.startswith("RESULT ")]
    logs = (
        (tmp_path / "controller.log").read_text(errors="replace")
        if (tmp_path / "controller.log").exists()
        else ""
    )
    assert lines, f"no result (rc {run.returncode}):\n{run.stdout[-3000:]}\n{run.stderr[-3000:]}"
    result = json.loads(lines[-1][len("RESULT ") :])
    context = json.dumps(result, indent=1) + "\n" + logs[-4000:]
    # Readiness before authority: the arm came only after the estimate was valid, and
    # every command sent while it was not (ATTITUDE.yaw still 0 at first) was neutral.
    assert result["estimate_valid_at"] is not None, context
    assert result["armed_at"] >= result["estimate_valid_at"], context
    assert result["armed_while_invalid"] == 0, context
    assert result["commands_while_invalid"] > 0 and result["non_neutral_while_invalid"] == 0
    # A refused arm (COMMAND_ACK FAILED + ArduSub's "Arm: ..." reason), retried.
    assert result["button_removed"] and result["refused_seen"], context
    refusals = [x for x in result["logs"] if x.startswith("arm refused")]
    assert refusals and "FAILED" in refusals[0] and "Must assign a disarm" in refusals[0]
    assert "armed (the autopilot's HEARTBEAT says so)" in result["logs"], context
    # It flies a short plan, then an operator DISARM holds.
    assert result["reached"] and result["distance"] < 0.5, context
    assert result["disarm_ok"] and not result["rearmed_after_disarm"], context
    assert result["authority"].startswith("disarmed"), context
    assert result["controller_alive"], context

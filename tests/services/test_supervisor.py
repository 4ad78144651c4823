"""The supervisor as a real process tree: order, liveliness, restart after a kill, clean stop."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from manta import msgs
from services.session import ZenohProfile
from services.supervisor import load_profile, profile_from_dict
from tests.services.test_watchdog import (
    observer,
    start_supervisor,
    stop_supervisor,
    wait_running,
)
from tests.services.test_watchdog import write_profile as write_profile_text


def query_status(session, vehicle: str) -> msgs.SupervisorStatus | None:
    replies = list(session.get(f"manta/{vehicle}/supervisor/status", timeout=2.0))
    for reply in replies:
        if reply.ok is not None:
            return msgs.decode(reply.ok.payload.to_bytes(), str(reply.ok.encoding))
    return None


def write_profile(path, hub, vehicle, out, log_dir):
    path.write_text(
        f"""
vehicle = "{vehicle}"
hub = "{hub}"
log_dir = "{log_dir}"
backoff_initial_s = 0.2
[[services]]
name = "recorder"
command = ["{{python}}", "-m", "services.recorder", "{{zenoh}}", "--out", "{out}"]
heartbeat_timeout_s = 3.0
"""
    )


def test_supervisor_restarts_a_killed_service_and_stops_cleanly(tmp_path, hub_endpoint, wait_until):
    vehicle = "sup1"
    profile_path = tmp_path / "test.toml"
    write_profile(profile_path, hub_endpoint, vehicle, tmp_path / "rec", tmp_path / "logs")
    supervisor = subprocess.Popen(
        [sys.executable, "-m", "services.supervisor", "--profile", str(profile_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )
    observer = zenoh.open(ZenohProfile(connect=(hub_endpoint,)).to_config())
    try:
        status = {}

        def recorder_running():
            status["s"] = query_status(observer, vehicle)
            s = status["s"]
            return s is not None and s.services[0].alive and s.services[0].state == "running"

        assert wait_until(recorder_running, timeout_s=30.0, period_s=0.2)
        first_pid = status["s"].services[0].pid
        os.kill(first_pid, signal.SIGKILL)

        def restarted():
            status["s"] = query_status(observer, vehicle)
            s = status["s"].services[0] if status["s"] else None
            return s is not None and s.restarts == 1 and s.alive and s.pid not in (0, first_pid)

        assert wait_until(restarted, timeout_s=30.0, period_s=0.2)
        assert status["s"].services[0].last_exit_code == -signal.SIGKILL
    finally:
        observer.close()
        supervisor.send_signal(signal.SIGINT)
        output, _ = supervisor.communicate(timeout=30)
    assert supervisor.returncode == 0
    text = output.decode()
    assert "[recorder]" in text  # the child's log comes through prefixed
    assert "exited with code -9" in text
    log = (tmp_path / "logs" / "recorder.log").read_text()
    assert log.count("--- start") == 2
    recordings = list((tmp_path / "rec").glob("*.mcap"))
    assert len(recordings) == 2  # one per recorder life, the second closed cleanly


def test_profile_with_unknown_key_is_refused_listing_valid_keys():
    with pytest.raises(ValueError, match="unknown keys \\['colour'\\]"):
        profile_from_dict("p", {"colour": "red"})
    with pytest.raises(ValueError, match="ready must be one of"):
        profile_from_dict("p", {"services": [{"name": "a", "command": ["x"], "ready": "soon"}]})


def test_unknown_profile_name_lists_known_profiles():
    with pytest.raises(FileNotFoundError, match="known:"):
        load_profile("no-such-profile")


def test_a_router_profile_puts_the_supervisor_and_services_on_the_router():
    profile = profile_from_dict(
        "veh",
        {
            "vehicle": "rov9",
            "router": "tcp/127.0.0.1:7447",
            "services": [{"name": "planner", "command": ["{python}", "{zenoh}"]}],
        },
    )
    assert profile.supervisor_zenoh().mode == "client"
    assert profile.supervisor_zenoh().connect == ("tcp/127.0.0.1:7447",)
    argv = profile.argv(profile.service("planner"))
    assert argv[argv.index("--zenoh-mode") + 1] == "client"
    assert argv[argv.index("--zenoh-connect") + 1] == "tcp/127.0.0.1:7447"


def test_shipped_vehicle_and_topside_profiles_use_the_router():
    assert load_profile("vehicle").router == "tcp/127.0.0.1:7447"
    assert load_profile("topside").router.endswith(":7447")
    assert load_profile("sim").router == ""


def _running(pid: int) -> bool:
    """A live process (a zombie waiting for its reaper counts as dead)."""
    try:
        with open(f"/proc/{pid}/stat") as stream:
            return stream.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


SLEEPERS = """
[[services]]
name = "recorder"
command = ["{python}", "-m", "services.recorder", "{zenoh}", "--out", "REC"]
[[services]]
name = "planner"
command = ["{python}", "-m", "services.planner", "{zenoh}"]
"""


def test_children_die_with_a_killed_supervisor(tmp_path, hub_endpoint, wait_until):
    """Defect 11: a SIGKILLed supervisor left every service running as an orphan."""
    vehicle = "sup2"
    profile = write_profile_text(
        tmp_path / "p.toml",
        hub_endpoint,
        vehicle,
        tmp_path / "logs",
        SLEEPERS.replace("REC", str(tmp_path / "rec")),
    )
    supervisor = start_supervisor(profile)
    session = observer(hub_endpoint)
    try:
        wait_running(session, vehicle, "planner", wait_until)
        pids = [s.pid for s in query_status(session, vehicle).services]
        assert all(pid > 0 for pid in pids) and len(pids) == 2
        supervisor.kill()
        supervisor.wait(timeout=10)
        assert wait_until(lambda: not any(_running(pid) for pid in pids), timeout_s=10.0)
        # Nothing of that stack still holds a token.
        assert wait_until(
            lambda: not list(session.liveliness().get(f"manta/{vehicle}/alive/*", timeout=0.5)),
            timeout_s=15.0,
            period_s=0.2,
        )
    finally:
        session.close()
        stop_supervisor(supervisor)


def test_a_restarted_supervisor_kills_the_orphans_of_the_last_run(
    tmp_path, hub_endpoint, wait_until
):
    """What a crash left (the pid file names it) is killed before anything starts again."""
    vehicle = "sup3"
    log_dir = tmp_path / "logs"
    log_dir.mkdir()
    orphan = subprocess.Popen(["sleep", "120"], start_new_session=True)
    with open(f"/proc/{orphan.pid}/stat") as stream:
        started = int(stream.read().rsplit(")", 1)[1].split()[19])
    (log_dir / f"supervisor-{vehicle}.pids").write_text(
        json.dumps({"planner": {"pid": orphan.pid, "start": started}})
    )
    profile = write_profile_text(
        tmp_path / "p.toml",
        hub_endpoint,
        vehicle,
        log_dir,
        SLEEPERS.replace("REC", str(tmp_path / "rec")).split('[[services]]\nname = "planner"')[0],
    )
    supervisor = start_supervisor(profile)
    try:
        assert wait_until(lambda: orphan.poll() is not None, timeout_s=30.0)
        assert orphan.returncode == -signal.SIGKILL
    finally:
        if orphan.poll() is None:
            orphan.kill()
        text = stop_supervisor(supervisor)
    assert f"killed 1 orphans of a previous run: [{orphan.pid}]" in text


def test_a_second_supervisor_for_the_same_vehicle_refuses(tmp_path, hub_endpoint, wait_until):
    """Defect 11: a second ``manta up`` ran two controllers, planners and recorders."""
    vehicle = "sup4"
    profile = write_profile_text(
        tmp_path / "p.toml",
        hub_endpoint,
        vehicle,
        tmp_path / "logs",
        SLEEPERS.replace("REC", str(tmp_path / "rec")).split('[[services]]\nname = "planner"')[0],
    )
    first = start_supervisor(profile)
    session = observer(hub_endpoint)
    try:
        wait_running(session, vehicle, "recorder", wait_until)
        second = subprocess.run(
            [sys.executable, "-m", "services.supervisor", "--profile", str(profile)],
            capture_output=True,
            text=True,
            timeout=60,
        )
        assert second.returncode == 3
        assert f"vehicle '{vehicle}' is already supervised" in second.stderr
        assert "Traceback" not in second.stderr + second.stdout
        # The first one's stack is untouched: still one recorder, never restarted.
        status = query_status(session, vehicle)
        assert [(s.name, s.restarts, s.state) for s in status.services] == [
            ("recorder", 0, "running")
        ]
    finally:
        session.close()
        stop_supervisor(first)
    assert first.returncode == 0


CRASHER = """
[[services]]
name = "crasher"
command = ["{python}", "-c", "import sys, time; time.sleep(0.1); sys.exit(3)"]
ready = "none"
"""


def test_a_crashing_service_backs_off_and_is_rate_limited(tmp_path, hub_endpoint, wait_until):
    vehicle = "sup5"
    profile = write_profile_text(
        tmp_path / "p.toml",
        hub_endpoint,
        vehicle,
        tmp_path / "logs",
        CRASHER,
        backoff_initial_s=0.2,
        max_starts=4,
        start_window_s=120.0,
    )
    supervisor = start_supervisor(profile)
    log = tmp_path / "logs" / "crasher.log"
    try:
        assert wait_until(
            lambda: log.is_file() and log.read_text().count("--- start") >= 4, timeout_s=30.0
        )
        time.sleep(2.0)  # a fifth start would come within 1.6 s of backoff
    finally:
        text = stop_supervisor(supervisor)
    assert log.read_text().count("--- start") == 4
    delays = [float(d) for d in re.findall(r"exited with code 3; restart in ([\d.]+) s", text)]
    assert delays[:4] == [0.0, 0.2, 0.4, 0.8]
    assert "crasher: 4 starts within 120 s (max_starts)" in text


FOUR = """
[[services]]
name = "recorder"
command = ["{python}", "-m", "services.recorder", "{zenoh}", "--out", "REC"]
[[services]]
name = "planner"
command = ["{python}", "-m", "services.planner", "{zenoh}"]
[[services]]
name = "monitor"
command = ["{python}", "-m", "services.monitor", "{zenoh}"]
[[services]]
name = "learner"
command = ["{python}", "-m", "services.learner", "{zenoh}"]
"""


def test_manta_status_lists_every_live_service(tmp_path, hub_endpoint, wait_until):
    """Defect 9: ``manta status`` listed 0-2 of 6 live services under "live tokens"."""
    vehicle = "sup6"
    profile = write_profile_text(
        tmp_path / "p.toml",
        hub_endpoint,
        vehicle,
        tmp_path / "logs",
        FOUR.replace("REC", str(tmp_path / "rec")),
    )
    supervisor = start_supervisor(profile)
    session = observer(hub_endpoint)
    try:
        wait_running(session, vehicle, "learner", wait_until)
        status = subprocess.run(
            [sys.executable, "-m", "manta.cli", "status", "--profile", str(profile)],
            capture_output=True,
            text=True,
            timeout=60,
        )
    finally:
        session.close()
        stop_supervisor(supervisor)
    assert status.returncode == 0, status.stderr[-2000:]
    assert "live tokens (5): learner, monitor, planner, recorder, supervisor" in status.stdout
    rows = [line.split() for line in status.stdout.splitlines()[3:]]
    assert [(row[0], row[1], row[4]) for row in rows] == [
        (name, "running", "yes") for name in ("recorder", "planner", "monitor", "learner")
    ]


def test_a_killed_service_comes_back_from_its_warm_standby(tmp_path, hub_endpoint, wait_until):
    """The restart starts no interpreter: the spare, imports done, takes over."""
    vehicle = "sup7"
    profile = write_profile_text(
        tmp_path / "p.toml",
        hub_endpoint,
        vehicle,
        tmp_path / "logs",
        '[[services]]\nname = "planner"\n'
        'command = ["{python}", "-m", "services.planner", "{zenoh}"]\n',
    )
    supervisor = start_supervisor(profile)
    session = observer(hub_endpoint)
    log = tmp_path / "logs" / "planner.log"
    try:
        first = wait_running(session, vehicle, "planner", wait_until)
        assert wait_until(lambda: "--- standby pid" in log.read_text(), timeout_s=20.0)
        spare = int(re.search(r"--- standby pid (\d+)", log.read_text()).group(1))
        time.sleep(1.0)  # its imports done
        os.kill(first.pid, signal.SIGKILL)
        found = {}

        def back():
            status = query_status(session, vehicle)
            found["s"] = status.services[0] if status else None
            s = found["s"]
            return s is not None and s.state == "running" and s.pid == spare

        assert wait_until(back, timeout_s=30.0, period_s=0.1), found
    finally:
        session.close()
        text = stop_supervisor(supervisor)
    assert f"(warm standby, pid {spare})" in log.read_text()
    assert "planner exited with code -9; restart in 0.0 s" in text


VERSIONED = """
import logging
from services.session import run_service
import versioned_lib

def main(service, args):
    service.log(logging.INFO, f"code version {versioned_lib.VERSION}")
    service.spin(lambda: None, period_s=0.1)

if __name__ == "__main__":
    raise SystemExit(run_service("versioned", "logs its code version", main))
"""


def test_a_standby_whose_code_changed_starts_cold_on_the_new_code(
    tmp_path, hub_endpoint, wait_until
):
    """An update under a running stack: a restart must not run the spare's stale modules."""
    vehicle = "sup8"
    (tmp_path / "versioned_svc.py").write_text(VERSIONED)
    (tmp_path / "versioned_lib.py").write_text("VERSION = 1\n")
    profile = write_profile_text(
        tmp_path / "p.toml",
        hub_endpoint,
        vehicle,
        tmp_path / "logs",
        f"""
        [[services]]
        name = "versioned"
        command = ["{{python}}", "-m", "versioned_svc", "{{zenoh}}"]
        env = {{ PYTHONPATH = "{tmp_path}:{Path(__file__).resolve().parents[2]}" }}
        """,
    )
    supervisor = start_supervisor(profile)
    session = observer(hub_endpoint)
    log = tmp_path / "logs" / "versioned.log"
    try:
        first = wait_running(session, vehicle, "versioned", wait_until)
        assert wait_until(lambda: "--- standby pid" in log.read_text(), timeout_s=20.0)
        time.sleep(1.0)  # the spare has imported version 1
        (tmp_path / "versioned_lib.py").write_text("VERSION = 2\n")  # what it imports
        os.kill(first.pid, signal.SIGKILL)
        assert wait_until(lambda: "code version 2" in log.read_text(), timeout_s=30.0)
    finally:
        session.close()
        stop_supervisor(supervisor)
    assert log.read_text().count("code version 1") == 1

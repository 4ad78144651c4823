"""Watchdogs that cannot be fooled, with a real supervisor, real children and real Zenoh.

Each test reproduces a defect of issue 17: a spoofed ``heartbeat/<name>`` kept
a hung service alive and a lost liveliness token was ignored (defect 4), a
hung simulator was never noticed (defect 3).
"""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest
import zenoh

from manta import msgs
from services.session import ZenohProfile

ROOT = Path(__file__).resolve().parents[2]


def query_status(session, vehicle: str) -> msgs.SupervisorStatus | None:
    for reply in session.get(f"manta/{vehicle}/supervisor/status", timeout=2.0):
        if reply.ok is not None:
            return msgs.decode(reply.ok.payload.to_bytes(), str(reply.ok.encoding))
    return None


def service_status(session, vehicle: str, name: str):
    status = query_status(session, vehicle)
    if status is None:
        return None
    return next((s for s in status.services if s.name == name), None)


def write_profile(path: Path, hub: str, vehicle: str, log_dir: Path, services: str, **extra):
    lines = [f'vehicle = "{vehicle}"', f'hub = "{hub}"', f'log_dir = "{log_dir}"']
    lines += [f"{key} = {value}" for key, value in extra.items()]
    path.write_text("\n".join(lines) + "\n" + textwrap.dedent(services))
    return path


def start_supervisor(profile_path: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "services.supervisor", "--profile", str(profile_path)],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        cwd=ROOT,
    )


def stop_supervisor(supervisor: subprocess.Popen) -> str:
    if supervisor.poll() is None:
        supervisor.send_signal(signal.SIGINT)
    output, _ = supervisor.communicate(timeout=60)
    return output.decode(errors="replace")


def observer(hub: str, timeout_s: float = 30.0) -> zenoh.Session:
    """A client of the hub, once it listens: it sees the supervisor's answers at once."""
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return zenoh.open(ZenohProfile(mode="client", listen=(), connect=(hub,)).to_config())
        except zenoh.ZError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.1)


def wait_running(session, vehicle: str, name: str, wait_until, timeout_s: float = 40.0):
    found = {}

    def running():
        found["s"] = service_status(session, vehicle, name)
        s = found["s"]
        return s is not None and s.state == "running" and s.alive and s.pid > 0

    assert wait_until(running, timeout_s=timeout_s, period_s=0.1), found.get("s")
    return found["s"]


def wait_new_pid(session, vehicle: str, name: str, old_pid: int, wait_until, timeout_s=30.0):
    found = {}

    def restarted():
        found["s"] = service_status(session, vehicle, name)
        s = found["s"]
        return s is not None and s.state == "running" and s.pid not in (0, old_pid)

    assert wait_until(restarted, timeout_s=timeout_s, period_s=0.1), found.get("s")
    return found["s"]


def test_a_spoofed_heartbeat_does_not_keep_a_hung_planner_alive(tmp_path, hub_endpoint, wait_until):
    vehicle = "wd1"
    profile = write_profile(
        tmp_path / "p.toml",
        hub_endpoint,
        vehicle,
        tmp_path / "logs",
        """
        [[services]]
        name = "planner"
        command = ["{python}", "-m", "services.planner", "{zenoh}"]
        """,
    )
    supervisor = start_supervisor(profile)
    session = observer(hub_endpoint)
    spoofs = 0
    try:
        first = wait_running(session, vehicle, "planner", wait_until)
        spoofer = session.declare_publisher(f"manta/{vehicle}/heartbeat/planner")
        os.kill(first.pid, signal.SIGSTOP)  # hung: token kept (lease 10 s), loop silent
        try:
            deadline = time.monotonic() + 30.0
            count = 10_000
            while time.monotonic() < deadline:
                # What another process can make: the hung child's name and pid, counts
                # going up, signed with a key it cannot know, or not signed at all.
                count += 1
                beat = msgs.Heartbeat(service="planner", pid=first.pid, count=count)
                payload, encoding = msgs.encode(beat)
                attachment = struct.pack("<Q", count) + (os.urandom(16) if count % 2 else b"")
                spoofer.put(payload, encoding=encoding, attachment=attachment)
                spoofs += 1
                s = service_status(session, vehicle, "planner")
                if s is not None and s.pid not in (0, first.pid) and s.state == "running":
                    break
                time.sleep(0.05)
        finally:
            try:
                os.kill(first.pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        second = wait_new_pid(session, vehicle, "planner", first.pid, wait_until)
        assert second.restarts == 1
        spoofer.undeclare()
    finally:
        session.close()
        text = stop_supervisor(supervisor)
    assert supervisor.returncode == 0
    assert "planner sent no valid heartbeat for" in text
    assert spoofs >= 4
    # Defect 6: each distinct reason is logged once, however often it repeats.
    assert text.count("heartbeat/planner refused: heartbeat signature does not match") == 1
    assert text.count("heartbeat/planner refused: heartbeat is not signed") == 1


LOSES_TOKEN = """
import logging, sys
sys.path.insert(0, {root!r})
from services.session import run_service

def main(service, args):
    state = {{"steps": 0}}
    def step():
        state["steps"] += 1
        if state["steps"] == 10:  # 1 s in: its token goes, its loop goes on
            service._token.undeclare()
            service._declared.remove(service._token)
            service.log(logging.INFO, "token undeclared")
    service.spin(step, period_s=0.1)

raise SystemExit(run_service("tokenless", "loses its token", main))
"""


def test_a_lost_liveliness_token_restarts_the_service(tmp_path, hub_endpoint, wait_until):
    vehicle = "wd2"
    script = tmp_path / "tokenless.py"
    script.write_text(LOSES_TOKEN.format(root=str(ROOT)))
    profile = write_profile(
        tmp_path / "p.toml",
        hub_endpoint,
        vehicle,
        tmp_path / "logs",
        f"""
        [[services]]
        name = "tokenless"
        command = ["{{python}}", "{script}", "{{zenoh}}"]
        """,
    )
    supervisor = start_supervisor(profile)
    session = observer(hub_endpoint)
    try:
        first = wait_running(session, vehicle, "tokenless", wait_until)
        second = wait_new_pid(session, vehicle, "tokenless", first.pid, wait_until)
        assert second.restarts >= 1
    finally:
        session.close()
        text = stop_supervisor(supervisor)
    assert "tokenless lost its liveliness token: killing" in text
    assert "exited with code" not in text.split("lost its liveliness token")[0]


@pytest.mark.slow
def test_a_stopped_simulator_is_noticed_and_restarted(tmp_path, hub_endpoint, wait_until):
    from tests.services.conftest import free_port

    vehicle = "wd3"
    port = free_port()
    profile = write_profile(
        tmp_path / "p.toml",
        hub_endpoint,
        vehicle,
        tmp_path / "logs",
        f"""
        [[services]]
        name = "sim"
        command = ["{{python}}", "-m", "sim_bridge", "--tcp", "127.0.0.1:{port}", "--zenoh",
                   "{{zenoh}}"]
        ready = "tcp:127.0.0.1:{port}"
        start_timeout_s = 60.0
        """,
    )
    supervisor = start_supervisor(profile)
    session = observer(hub_endpoint)
    try:
        first = wait_running(session, vehicle, "sim", wait_until, timeout_s=60.0)
        # The simulator beats from its loop: wait for its heartbeat to be counted.
        assert wait_until(
            lambda: service_status(session, vehicle, "sim").heartbeat_age_s >= 0.0,
            timeout_s=20.0,
            period_s=0.1,
        )
        os.kill(first.pid, signal.SIGSTOP)  # TCP port still accepts: only the heartbeat tells
        try:
            second = wait_new_pid(session, vehicle, "sim", first.pid, wait_until, timeout_s=60.0)
        finally:
            try:
                os.kill(first.pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
        assert second.restarts == 1
    finally:
        session.close()
        text = stop_supervisor(supervisor)
    assert "sim sent no valid heartbeat for" in text

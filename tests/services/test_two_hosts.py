"""Vehicle and topside as two hosts: two network namespaces joined by a veth link.

The vehicle namespace runs the router, the simulator and the controller; the
topside one runs the planner and ``manta send``. Every byte between them
crosses the veth link through the router, as over a real tether.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import sys
import uuid
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

REPO = Path(__file__).resolve().parents[2]


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=10)


@pytest.fixture
def two_hosts():
    """(vehicle namespace, topside namespace, vehicle address) on a fresh veth link."""
    if os.geteuid() != 0 or shutil.which("ip") is None:
        pytest.skip("network namespaces need root and iproute2")
    tag = uuid.uuid4().hex[:6]
    vehicle, topside = f"mv{tag}", f"mt{tag}"
    subnet = 64 + int(tag[:2], 16) % 128
    vehicle_ip, topside_ip = f"10.213.{subnet}.1", f"10.213.{subnet}.2"
    try:
        _ip("netns", "add", vehicle)
        _ip("netns", "add", topside)
    except subprocess.CalledProcessError as exc:
        pytest.skip(f"cannot create network namespaces here: {exc.stderr!r}")
    try:
        _ip("link", "add", f"v{tag}", "type", "veth", "peer", "name", f"t{tag}")
        _ip("link", "set", f"v{tag}", "netns", vehicle)
        _ip("link", "set", f"t{tag}", "netns", topside)
        ends = ((vehicle, f"v{tag}", vehicle_ip), (topside, f"t{tag}", topside_ip))
        for ns, dev, address in ends:
            _ip("-n", ns, "addr", "add", f"{address}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield vehicle, topside, vehicle_ip
    finally:
        for ns in (vehicle, topside):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


def start_in(ns: str, *argv: str, log: Path) -> subprocess.Popen:
    stream = open(log, "wb")  # noqa: SIM115 - the process owns it until it ends
    return subprocess.Popen(
        ["ip", "netns", "exec", ns, sys.executable, *argv],
        cwd=REPO,
        stdout=stream,
        stderr=subprocess.STDOUT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def test_controller_on_the_vehicle_follows_a_plan_made_topside_through_the_router(
    two_hosts, tmp_path
):
    vehicle_ns, topside_ns, vehicle_ip = two_hosts
    router = f"tcp/{vehicle_ip}:7447"
    client = ["--vehicle", "rov2", "--zenoh-mode", "client", "--zenoh-connect", router]
    processes = []
    try:
        processes.append(
            start_in(vehicle_ns, "-m", "services.router", "--listen", router,
                     log=tmp_path / "router.log")
        )  # fmt: skip
        processes.append(
            start_in(vehicle_ns, "-m", "sim_bridge", "--tcp", "127.0.0.1:5760",
                     "--udp-client", "", log=tmp_path / "sim.log")
        )  # fmt: skip
        processes.append(
            start_in(vehicle_ns, "-m", "services.controller", *client,
                     "--mavlink", "tcp:127.0.0.1:5760", log=tmp_path / "controller.log")
        )  # fmt: skip
        processes.append(
            start_in(topside_ns, "-m", "services.planner", *client, log=tmp_path / "planner.log")
        )
        send = subprocess.run(
            ["ip", "netns", "exec", topside_ns, sys.executable, "-m", "manta.cli.send",
             "1.0", "0.5", "-2.5", "--router", router, "--vehicle", "rov2",
             "--tolerance", "0.3", "--timeout", "90"],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=180,
        )  # fmt: skip
        logs = {p.name: p.read_text(errors="replace")[-1500:] for p in tmp_path.glob("*.log")}
        assert send.returncode == 0, (send.stdout[-2000:], send.stderr[-2000:], logs)
        assert "arrived" in send.stdout
        # The plan went topside -> vehicle: the controller logged tracking it.
        # (Plan ids are wall-clock based, unique across restarts: not 1, 2, ...)
        assert re.search(r"tracking plan \d+", (tmp_path / "controller.log").read_text())
        assert re.search(r"plan \d+:", (tmp_path / "planner.log").read_text())
    finally:
        for process in reversed(processes):
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        for process in reversed(processes):
            try:
                process.wait(timeout=15)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait(timeout=5)

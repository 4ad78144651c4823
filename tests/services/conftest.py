"""Shared fixtures: a free loopback port per test and a hub peer to connect to; reading
a Rerun recording back."""

from __future__ import annotations

import re
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from services.session import ZenohProfile


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def wait_until(predicate, timeout_s: float = 10.0, period_s: float = 0.02) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period_s)
    return bool(predicate())


RERUN = Path(sys.executable).parent / "rerun"


def rrd_entities(path: Path) -> dict[str, str]:
    """Entity path -> its data columns, from ``rerun rrd print``."""
    out = subprocess.run(
        [str(RERUN), "rrd", "print", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout
    entities: dict[str, str] = {}
    for line in out.splitlines():
        match = re.search(r" - (/\S*) - data columns: \[(.*)\]", line)
        if match:
            entities[match.group(1)] = entities.get(match.group(1), "") + match.group(2)
    return entities


@pytest.fixture(name="wait_until")
def wait_until_fixture():
    """``wait_until(predicate, timeout_s)``: poll until true; every wait in a test is bounded."""
    return wait_until


@pytest.fixture
def hub_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


@pytest.fixture
def hub(hub_endpoint):
    """A peer session listening on the test's hub endpoint (what the supervisor is in a stack)."""
    session = zenoh.open(ZenohProfile.hub(hub_endpoint).to_config())
    try:
        yield session
    finally:
        session.close()


@pytest.fixture
def peer_profile(hub_endpoint) -> ZenohProfile:
    return ZenohProfile(connect=(hub_endpoint,))

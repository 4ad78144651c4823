"""Recording that survives a SIGKILL (issue 17, defect 8): a real recorder process, real
Zenoh, real MCAP read back with the mcap library's indexed reader.

A killed recorder left an MCAP with no index (the indexed reader failed) and lost
1.8-4.6 s of data. Now it flushes every 0.1 s and the next recorder start (or
``manta view``) rewrites the file with its index.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from manta import msgs
from manta.keys import Keys
from services.recorder import is_indexed
from services.session import Service

ROOT = Path(__file__).resolve().parents[2]


def start_recorder(vehicle: str, hub_endpoint: str, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "services.recorder", "--vehicle", vehicle]
        + ["--zenoh-connect", hub_endpoint, "--out", str(out)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )


def indexed_messages(path: Path) -> list:
    """Every message through the seeking, indexed reader (it needs the summary)."""
    with open(path, "rb") as stream:
        reader = make_reader(stream)
        summary = reader.get_summary()
        assert summary is not None and summary.chunk_indexes
        return list(reader.iter_messages())


def killed_recording(vehicle, hub_endpoint, peer_profile, wait_until, out: Path):
    """Record a 200 Hz stream, SIGKILL the recorder mid-stream: (file, kill time ns, states)."""
    keys = Keys(vehicle)
    process = start_recorder(vehicle, hub_endpoint, out)
    stop = threading.Event()
    try:
        with Service("talker", peer_profile, keys) as talker:
            states = talker.publisher(keys.vehicle_state, msgs.VehicleState)
            assert wait_until(lambda: states._publisher.matching_status.matching, timeout_s=20.0)

            def stream():
                index = 0
                while not stop.is_set():
                    index += 1
                    states.put(msgs.VehicleState(position=msgs.Vector3(x=index)))
                    time.sleep(0.005)

            thread = threading.Thread(target=stream)
            thread.start()
            try:
                time.sleep(2.0)
                killed_at = time.time_ns()
                os.kill(process.pid, signal.SIGKILL)
                process.wait(timeout=10)
            finally:
                stop.set()
                thread.join(timeout=5)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10)
    assert process.returncode == -signal.SIGKILL
    files = sorted(out.glob("*.mcap"))
    assert len(files) == 1
    return files[0], killed_at, keys.vehicle_state


def test_a_killed_recording_is_repaired_by_the_next_recorder_and_loses_under_half_a_second(
    hub, hub_endpoint, peer_profile, wait_until, tmp_path
):
    out = tmp_path / "rec"
    path, killed_at, topic = killed_recording("surv1", hub_endpoint, peer_profile, wait_until, out)
    assert not is_indexed(path)
    with open(path, "rb") as stream, pytest.raises(Exception):  # noqa: B017 - the defect
        list(make_reader(stream).iter_messages())

    second = start_recorder("surv1", hub_endpoint, out)
    try:
        assert wait_until(lambda: is_indexed(path), timeout_s=30.0, period_s=0.1)
    finally:
        second.send_signal(signal.SIGINT)
        _, err = second.communicate(timeout=30)
    assert second.returncode == 0, err.decode()[-2000:]
    assert f"repaired unindexed {path}" in err.decode()
    assert (path.parent / (path.name + ".bak")).is_file()

    records = [m for _, c, m in indexed_messages(path) if c.topic == topic]
    assert len(records) > 100
    last = max(m.log_time for m in records)
    assert 0 <= killed_at - last <= 0.5e9, f"lost {(killed_at - last) / 1e9:.3f} s"
    # The second recorder's own file closed cleanly; nothing else left unindexed.
    assert all(is_indexed(p) for p in out.glob("*.mcap"))


@pytest.mark.slow
def test_manta_view_repairs_an_unindexed_recording(
    hub, hub_endpoint, peer_profile, wait_until, tmp_path
):
    out = tmp_path / "rec"
    path, _, topic = killed_recording("surv2", hub_endpoint, peer_profile, wait_until, out)
    assert not is_indexed(path)
    view = subprocess.run(
        [sys.executable, "-m", "manta.cli", "view", str(path), "--save", str(tmp_path / "v.rrd")],
        capture_output=True,
        text=True,
        timeout=300,
        cwd=ROOT,
    )
    assert view.returncode == 0, view.stderr[-2000:]
    assert f"repaired unindexed {path}" in view.stdout
    assert "complete" in view.stdout and "cut short" not in view.stdout
    assert sum(c.topic == topic for _, c, _ in indexed_messages(path)) > 100

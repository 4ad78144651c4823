"""The recorder over real Zenoh into real MCAP files, read back with the mcap library."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from manta import msgs
from manta.keys import Keys
from services.recorder import Recorder, RecorderConfig, read_recording
from services.session import Service


def read_all(path):
    with open(path, "rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return list(reader.iter_decoded_messages())


def test_recorded_file_has_one_channel_per_key_with_protobuf_schemas(
    hub, peer_profile, wait_until, tmp_path
):
    keys = Keys("rec1")
    out = tmp_path / "run.mcap"
    with (
        Service("recorder", peer_profile, keys) as rec_service,
        Service("talker", peer_profile, keys) as talker,
    ):
        recorder = Recorder(rec_service, RecorderConfig(out=str(out), flush_period_s=0.05))
        states = talker.publisher(keys.vehicle_state, msgs.VehicleState)
        poses = talker.publisher(keys.vehicle_pose, msgs.PoseInFrame)
        assert wait_until(lambda: states._publisher.matching_status.matching, timeout_s=5.0)
        for index in range(200):
            states.put(
                msgs.VehicleState(header=talker.next_header(), position=msgs.Vector3(x=index))
            )
            pose = msgs.PoseInFrame(frame_id="world")
            pose.pose.position.x = float(index)
            poses.put(pose)
        assert wait_until(
            lambda: (
                recorder.drain() >= 0
                and recorder.stats.written_by_key.get(keys.vehicle_pose, 0) == 200
            ),
            timeout_s=10.0,
        )
        recorder.finish()
    records = read_all(out)
    by_topic: dict[str, list] = {}
    for schema, channel, message, decoded in records:
        by_topic.setdefault(channel.topic, []).append((schema, channel, message, decoded))
    state_records = by_topic[keys.vehicle_state]
    assert [r[3].position.x for r in state_records] == [float(i) for i in range(200)]
    assert state_records[0][0].name == "manta.VehicleState"
    assert state_records[0][0].encoding == "protobuf"
    assert state_records[0][1].metadata["zenoh_key"] == keys.vehicle_state
    assert by_topic[keys.vehicle_pose][0][0].name == "foxglove.PoseInFrame"
    assert [r[2].sequence for r in state_records] == list(range(1, 201))
    for _, _, message, _ in state_records:
        assert message.log_time >= message.publish_time > 0
    assert recorder.stats.missing_by_key == {}
    recorded, complete = read_recording(out)
    assert complete
    assert sum(r.topic == keys.vehicle_state for r in recorded) == 200


def test_recorder_drops_and_logs_a_sample_it_cannot_parse(hub, peer_profile, wait_until, tmp_path):
    keys = Keys("rec2")
    out = tmp_path / "bad.mcap"
    with (
        Service("recorder", peer_profile, keys) as rec_service,
        Service("talker", peer_profile, keys) as talker,
    ):
        recorder = Recorder(rec_service, RecorderConfig(out=str(out)))
        raw = talker.session.declare_publisher(keys.monitor_status)
        assert wait_until(lambda: raw.matching_status.matching, timeout_s=5.0)
        raw.put(b"\xff\xff\xff", encoding=msgs.encoding_for(msgs.MonitorStatus))
        raw.put(b"plain text", encoding="text/plain")
        raw.put(
            msgs.MonitorStatus(closest_index=3).SerializeToString(),
            encoding=msgs.encoding_for(msgs.MonitorStatus),
        )
        assert wait_until(
            lambda: (
                recorder.drain() >= 0
                and recorder.stats.written_by_key.get(keys.monitor_status) == 1
            ),
            timeout_s=5.0,
        )
        raw.undeclare()
        recorder.finish()
    assert recorder.stats.dropped_by_key == {keys.monitor_status: 2}
    decoded = [d for _, c, _, d in read_all(out) if c.topic == keys.monitor_status]
    assert [d.closest_index for d in decoded] == [3]


def test_sigkilled_recorder_leaves_a_file_readable_up_to_its_last_flush(
    hub, hub_endpoint, peer_profile, wait_until, tmp_path
):
    keys = Keys("rec3")
    out = tmp_path / "killed.mcap"
    process = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "services.recorder",
            "--vehicle",
            keys.vehicle,
            "--zenoh-connect",
            hub_endpoint,
            "--out",
            str(out),
            "--flush-period",
            "0.1",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
    )
    try:
        with Service("talker", peer_profile, keys) as talker:
            states = talker.publisher(keys.vehicle_state, msgs.VehicleState)
            assert wait_until(lambda: states._publisher.matching_status.matching, timeout_s=15.0)
            for index in range(300):
                states.put(msgs.VehicleState(position=msgs.Vector3(x=index)))
                time.sleep(0.002)
            time.sleep(1.0)  # several flush periods after the last sample
            os.kill(process.pid, signal.SIGKILL)
            process.wait(timeout=10)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait(timeout=10)
    assert process.returncode == -signal.SIGKILL
    records, complete = read_recording(out)
    assert not complete  # no summary or footer after a SIGKILL
    xs = [r.message.position.x for r in records if r.topic == keys.vehicle_state]
    assert xs == [float(i) for i in range(300)]

"""The controller's MC-PILCO law: loading, refusing, hot-swapping (real Zenoh, real simulator)."""

from __future__ import annotations

import json
import threading

import numpy as np
import pytest
import torch
import zenoh

from manta import msgs
from manta import msgs_convert as convert
from manta.cli.learn import sim_stack
from manta.control.pd import PDController
from manta.control.policy import PolicyParams, TrackingPolicy
from manta.control.references import Reference
from manta.control.vehicle import Observation
from manta.keys import Keys
from manta.model import frames
from services import policy_law
from services.session import ZenohProfile


def _policy(version: int, seed: int = 0) -> TrackingPolicy:
    policy = TrackingPolicy(PolicyParams(), generator=torch.Generator().manual_seed(seed))
    with torch.no_grad():
        policy.net[-1].weight.mul_(10.0)  # a visible, non-trivial action
    policy.version = version
    return policy


def _obs(pose=(0.0, 0.0, -1.0, 0.2), nu=(0.1, 0.0, 0.0, 0.0)) -> Observation:
    return Observation(0.0, np.array(pose), np.array(nu), np.zeros(2), np.zeros(2))


def _hold(pose) -> Reference:
    pose = np.asarray(pose, dtype=float)
    return Reference(np.vstack([pose, pose]), np.zeros((2, 4)), name="hold")


def _log(records):
    return lambda level, text: records.append((level, text))


# -- the law --------------------------------------------------------------------------


def test_policy_law_acts_exactly_as_the_policy_does_in_process():
    policy = _policy(3)
    law = policy_law.PolicyLaw(policy, PDController())
    reference = _hold((0.5, -0.2, -1.3, 0.6))
    obs = _obs()
    np.testing.assert_array_equal(law.act(obs, reference, 0), policy.act(obs, reference, 0))
    assert law.name == "mc_pilco:3" and law.policy_id == 3


def test_policy_law_lets_pd_answer_in_a_mode_the_policy_was_not_trained_for():
    law = policy_law.PolicyLaw(_policy(1), PDController())
    law.mode = "MANUAL"
    action = law.act(_obs(), _hold((0.5, 0.0, -1.0, 0.2)), 0)
    assert action.shape == (6,)  # PD's MANUAL channels, not the policy's four


def test_a_published_policy_round_trips_through_its_message():
    message = policy_law.policy_message(_policy(4, seed=2))
    loaded = policy_law.policy_from_message(message)
    assert loaded.version == 4 and message.kind == "mc_pilco" and message.policy_id == 4


@pytest.mark.parametrize(
    "corrupt, reason",
    [
        (lambda m: setattr(m, "kind", "lqr"), "policy kind must be 'mc_pilco'"),
        (lambda m: setattr(m, "parameters", b""), "must hold 1"),
        (lambda m: setattr(m, "parameters", m.parameters[:-200]), "weights could not be read"),
        (lambda m: setattr(m, "parameters", b"not json\n"), "no valid header"),
        (lambda m: setattr(m, "policy_id", 9), "version 4 but the message says 9"),
        (
            lambda m: setattr(
                m,
                "parameters",
                json.dumps({"format": "manta.mcpilco.policy", "version": 7}).encode() + b"\n",
            ),
            "version must be 1",
        ),
        (
            lambda m: setattr(
                m,
                "parameters",
                json.dumps({"format": "manta.mcpilco.policy", "version": 1}).encode() + b"\n",
            ),
            "header is incomplete",
        ),
    ],
)
def test_an_unloadable_policy_message_is_refused_with_the_reason(corrupt, reason):
    message = policy_law.policy_message(_policy(4))
    corrupt(message)
    with pytest.raises(ValueError, match=reason):
        policy_law.policy_from_message(message)


def test_a_wrong_shape_policy_is_refused_and_the_law_in_force_is_kept():
    pd = PDController()
    current = policy_law.PolicyLaw(_policy(1), pd)
    other = TrackingPolicy(PolicyParams(hidden=(8,)))
    other.version = 2
    message = policy_law.policy_message(other)
    # the header claims the paper's shape but the weights are another network's
    head, _, body = message.parameters.partition(b"\n")
    header = json.loads(head)
    header["params"]["hidden"] = [32, 64]
    message.parameters = json.dumps(header).encode() + b"\n" + body
    records = []
    assert policy_law.offer_policy(message, current, pd, _log(records)) is current
    assert "refused policy 2" in records[-1][1] and "keeping mc_pilco:1" in records[-1][1]


def test_pd_announcements_and_republications_do_not_change_the_law():
    pd = PDController()
    current = policy_law.PolicyLaw(_policy(1), pd)
    records = []
    pd_message = msgs.Policy(policy_id=0, kind="pd", parameters=b"{}")
    assert policy_law.offer_policy(pd_message, current, pd, _log(records)) is current
    same = policy_law.policy_message(_policy(1))
    assert policy_law.offer_policy(same, current, pd, _log(records)) is current
    newer = policy_law.offer_policy(
        policy_law.policy_message(_policy(2)), current, pd, _log(records)
    )
    assert newer.name == "mc_pilco:2" and records == [
        (20, "policy mc_pilco:2 in force (was mc_pilco:1)")
    ]


@pytest.mark.parametrize(
    "channels, reason",
    [
        ([0.1, 0.2], "4 \\(STABILIZE\\) or 6"),
        ([0.1, np.nan, 0, 0], "finite"),
        ([2, 0, 0, 0], "\\[-1, 1\\]"),
    ],
)
def test_a_bad_override_is_refused_naming_the_problem(channels, reason):
    with pytest.raises(ValueError, match=reason):
        policy_law.override_channels(msgs.ControlCommand(channels=channels))


def test_a_four_channel_override_leaves_roll_and_pitch_neutral():
    six = policy_law.override_channels(msgs.ControlCommand(channels=[0.1, -0.2, 0.3, -0.4]))
    np.testing.assert_array_equal(six, [0.1, -0.2, 0.3, -0.4, 0.0, 0.0])


# -- the controller over MAVLink and Zenoh --------------------------------------------


class _Watch:
    """vehicle/cmd, vehicle/state and log/controller as they come."""

    def __init__(self, session, keys: Keys) -> None:
        self.lock = threading.Lock()
        self.commands: list[msgs.ControlCommand] = []
        self.states: dict[int, msgs.VehicleState] = {}
        self.logs: list[str] = []

        def on(kind):
            def handler(sample):
                payload = sample.payload.to_bytes()
                with self.lock:
                    if kind == "cmd":
                        self.commands.append(msgs.ControlCommand.FromString(payload))
                    elif kind == "state":
                        state = msgs.VehicleState.FromString(payload)
                        self.states[state.header.stamp_ns] = state
                    else:
                        self.logs.append(msgs.Log.FromString(payload).message)

            return handler

        self.subscribers = [
            session.declare_subscriber(keys.vehicle_cmd, on("cmd")),
            session.declare_subscriber(keys.vehicle_state, on("state")),
            session.declare_subscriber(keys.log("controller"), on("log")),
        ]

    def laws_since(self, start: int) -> list[str]:
        with self.lock:
            return [c.law for c in self.commands[start:]]

    def count(self) -> int:
        with self.lock:
            return len(self.commands)


def _observation_of(state: msgs.VehicleState) -> Observation:
    q = state.orientation
    rpy = frames.quat_wxyz_to_euler((q.w, q.x, q.y, q.z))
    p, v, w = (convert.array3(x) for x in (state.position, state.linear_velocity,
                                           state.angular_velocity))  # fmt: skip
    return Observation(0.0, np.array([*p, rpy[2]]), np.array([*v, w[2]]), rpy[:2], w[:2])


@pytest.mark.slow
def test_controller_hot_swaps_to_a_published_policy_and_refuses_a_corrupt_one(tmp_path, wait_until):
    start_policy = _policy(1, seed=1)
    start_policy.save(tmp_path / "start.bin")
    keys = Keys("sim")
    with sim_stack(controller_args=["--policy", str(tmp_path / "start.bin")]) as hub:
        session = zenoh.open(ZenohProfile(connect=(hub,)).to_config())
        try:
            watch = _Watch(session, keys)

            def flying(law):
                with watch.lock:
                    return [
                        c for c in watch.commands if c.law == law and c.HasField("position_error")
                    ]

            # the file given at start flies once the controller has armed the vehicle
            assert wait_until(lambda: len(flying("mc_pilco:1")) > 10, 60.0)

            # its channels are the policy's for the controller's state and hold reference
            command = flying("mc_pilco:1")[-1]
            with watch.lock:
                state = watch.states[command.state_stamp_ns]
            obs = _observation_of(state)
            ref = np.array(
                [
                    *(obs.pose[:3] + convert.array3(command.position_error)),
                    obs.pose[3] + command.yaw_error,
                ]
            )
            expected = start_policy.act(obs, _hold(ref), 0)
            np.testing.assert_allclose(command.channels[:4], expected, atol=2e-3)

            publisher = session.declare_publisher(
                keys.learner_policy, encoding=zenoh.Encoding(msgs.encoding_for(msgs.Policy))
            )
            publisher.put(policy_law.policy_message(_policy(2, seed=2)).SerializeToString())
            mark = watch.count()
            assert wait_until(lambda: "mc_pilco:2" in watch.laws_since(mark), 10.0)

            corrupt = policy_law.policy_message(_policy(3, seed=3))
            corrupt.parameters = corrupt.parameters[:-300]
            publisher.put(corrupt.SerializeToString())
            assert wait_until(lambda: any("refused policy 3" in t for t in watch.logs), 10.0)
            mark = watch.count()
            assert wait_until(lambda: watch.count() - mark >= 50, 10.0)
            later = watch.laws_since(mark)
            assert set(later) == {"mc_pilco:2"}  # still flying the one it had, every period
            with watch.lock:
                assert not any(c.holding for c in watch.commands[mark:])
            publisher.undeclare()
        finally:
            session.close()

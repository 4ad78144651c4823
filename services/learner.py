"""learner: records trial data (states and commands per plan) and announces the policy.

| key (under ``manta/<vehicle>/``) | type | does |
|---|---|---|
| ``plan/active`` | manta.Plan | subscribes: a new plan ends one trial and starts the next |
| ``vehicle/state`` | manta.VehicleState | subscribes: the trial's states |
| ``vehicle/cmd`` | manta.ControlCommand | subscribes: the trial's actions |
| ``learner/trial`` | manta.TrialRecord | publishes each finished trial |
| ``learner/policy`` | manta.Policy | publishes the policy in force (PD until MC-PILCO trains) |

With ``--train`` it runs MC-PILCO's learning trials live (:class:`LiveTraining`):
``manta.control.learner.Learner`` drives :class:`services.live_vehicle.LiveVehicle`
(the controller over MAVLink, actions on ``vehicle/override``), writes the
same trial folders as the in-process ``manta learn``, and publishes each new
policy on ``learner/policy`` (kind ``mc_pilco``, the policy file as
parameters), which the controller hot-swaps to. A policy with a non-finite
weight is never published (logged; the one in force stays).
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import asdict
from pathlib import Path

from manta import msgs
from manta.control.pd import PDParams
from services import policy_law
from services.live_vehicle import LiveVehicle, LiveVehicleConfig
from services.session import Service, run_service

MAX_TRIAL_SAMPLES = 50 * 120  # two minutes at 50 Hz


class Learner:
    def __init__(self, service: Service, trial_length_s: float) -> None:
        if not 1.0 <= trial_length_s <= 600.0:
            raise ValueError(f"trial_length_s must be in [1, 600] s (got {trial_length_s})")
        self.service = service
        self.trial_length_s = trial_length_s
        self._lock = threading.Lock()
        self.trial = msgs.TrialRecord(trial_id=1)
        self.trials_published = 0
        keys = service.keys
        self.trials = service.publisher(keys.learner_trial, msgs.TrialRecord)
        self.policy = service.publisher(keys.learner_policy, msgs.Policy)
        service.subscribe(keys.plan_active, msgs.Plan, self.on_plan)
        service.subscribe(keys.vehicle_state, msgs.VehicleState, self.on_state)
        service.subscribe(keys.vehicle_cmd, msgs.ControlCommand, self.on_command)
        self._ticks = 0

    def on_plan(self, _key, plan: msgs.Plan) -> None:
        self.finish_trial(next_plan_id=plan.plan_id)

    def on_state(self, _key, state: msgs.VehicleState) -> None:
        with self._lock:
            if len(self.trial.states) < MAX_TRIAL_SAMPLES:
                self.trial.states.append(state)

    def on_command(self, _key, command: msgs.ControlCommand) -> None:
        with self._lock:
            if len(self.trial.commands) < MAX_TRIAL_SAMPLES:
                self.trial.commands.append(command)

    def finish_trial(self, next_plan_id: int | None = None) -> None:
        with self._lock:
            finished = self.trial
            self.trial = msgs.TrialRecord(
                trial_id=finished.trial_id + 1,
                plan_id=next_plan_id if next_plan_id is not None else finished.plan_id,
            )
        if finished.states or finished.commands:
            finished.header.CopyFrom(self.service.next_header())
            self.trials.put(finished)
            self.trials_published += 1
            self.service.log(
                logging.INFO,
                f"trial {finished.trial_id}: {len(finished.states)} states, "
                f"{len(finished.commands)} commands",
            )

    def publish_policy(self) -> None:
        params = json.dumps(asdict(PDParams())).encode()
        self.policy.put(
            msgs.Policy(
                header=self.service.next_header(), policy_id=0, kind="pd", parameters=params
            )
        )

    def step(self) -> None:
        self._ticks += 1
        if self._ticks % 50 == 1:  # every 5 s, so late joiners learn the policy
            self.publish_policy()
        with self._lock:
            span = len(self.trial.states) / 50.0
        if span >= self.trial_length_s:
            self.finish_trial()


def _publishing_learner(publish):
    """manta.control.learner.Learner whose every saved trial with a policy also publishes it."""
    from manta.control.learner import Learner as TrialLearner

    class PublishingLearner(TrialLearner):
        def _save(self, record) -> None:
            super()._save(record)
            if record.policy is not None:
                publish(record.policy)

    return PublishingLearner


class LiveTraining:
    """MC-PILCO's trials on the live vehicle, run on a thread beside the service loop.

    Args:
        service: the learner's Zenoh service.
        reference: the training reference (``manta.control.references.Reference``).
        profile: a learning profile name or object (``manta.control.mcpilco``).
        out_dir: the trial folders (as the in-process ``manta learn``).
        seed, device: as ``manta.control.learner.Learner``.
        vehicle: how the trials drive and reset the vehicle.
        progress: callable(str) for one-line progress (also logged).
    """

    REPUBLISH_PERIOD_S = 5.0

    def __init__(
        self,
        service: Service,
        reference,
        profile="cpu",
        out_dir=None,
        seed: int = 0,
        device: str = "auto",
        vehicle: LiveVehicleConfig | None = None,
        progress=None,
    ) -> None:
        self.service = service
        self._progress = progress
        self.vehicle = LiveVehicle(service, vehicle)
        self.publisher = service.publisher(service.keys.learner_policy, msgs.Policy)
        self.in_force: msgs.Policy | None = None
        self.published = 0
        self.result = None
        self.error: BaseException | None = None
        self.done = threading.Event()
        self._last_publish = 0.0
        learner_class = _publishing_learner(self.publish)
        self.learner = learner_class(
            self.vehicle,
            reference,
            profile,
            out_dir=out_dir,
            seed=seed,
            device=device,
            progress=self.progress,
        )
        self._thread = threading.Thread(target=self._run, name="live-training", daemon=True)

    def progress(self, text: str) -> None:
        self.service.log(logging.INFO, text)
        if self._progress is not None:
            self._progress(text)

    def start(self) -> None:
        self._thread.start()

    def _run(self) -> None:
        try:
            self.result = self.learner.run()
            self.progress(
                f"live trials done; {self.vehicle.late_periods} actions were held for more "
                "than one control period (real-time slips)"
            )
        except Exception as exc:  # noqa: BLE001 - reported by the loop, the service stays up
            self.error = exc
            self.service.log(logging.ERROR, f"live learning failed: {type(exc).__name__}: {exc}")
        finally:
            self.done.set()

    def publish(self, policy) -> None:
        import torch

        finite = all(bool(torch.isfinite(p).all()) for p in policy.state_dict().values())
        if not finite:
            self.service.log(
                logging.ERROR,
                f"policy {policy.version} has non-finite weights: not published; "
                "the controller keeps the one in force",
            )
            return
        message = policy_law.policy_message(policy, self.service.next_header())
        self.in_force = message
        self.republish()
        self.published += 1
        self.progress(f"published policy {policy.version} on {self.service.keys.learner_policy}")

    def republish(self) -> None:
        if self.in_force is not None:
            self.publisher.put(self.in_force)
            self._last_publish = time.monotonic()

    def step(self) -> None:
        """The service loop's period: late joiners learn the policy in force."""
        if time.monotonic() - self._last_publish >= self.REPUBLISH_PERIOD_S:
            self.republish()


def main(service: Service, args) -> None:
    if args.train:
        train(service, args)
        return
    learner = Learner(service, args.trial_length)
    try:
        service.spin(learner.step, period_s=0.1)
    finally:
        learner.finish_trial()


def train(service: Service, args) -> None:
    from manta.control.references import reference_named

    training = LiveTraining(
        service,
        reference_named(args.reference, args.duration),
        args.profile,
        out_dir=Path(args.out),
        seed=args.seed,
        device=args.device,
        vehicle=LiveVehicleConfig(reset=args.reset),
    )
    training.start()

    def step() -> None:
        training.step()
        if training.done.is_set() and args.exit_when_done:
            service.stop_event.set()

    service.spin(step, period_s=0.1)


def add_arguments(parser) -> None:
    parser.add_argument("--trial-length", type=float, default=60.0, help="s of states per trial")
    parser.add_argument(
        "--train", action="store_true", help="run MC-PILCO's trials live (see the docstring)"
    )
    parser.add_argument("--profile", default="cpu", help="--train: paper, cpu or tiny")
    parser.add_argument("--reference", default="training", help="--train: training or FAMILY:SEED")
    parser.add_argument("--duration", type=float, default=30.0, help="--train: reference [s]")
    parser.add_argument("--out", default="results/learn-live", help="--train: trial folders")
    parser.add_argument("--seed", type=int, default=0, help="--train: learning seed")
    parser.add_argument("--device", default="auto", help="--train: auto, cpu or cuda")
    parser.add_argument(
        "--reset", default="auto", choices=("auto", "sim", "fly"), help="--train: trial resets"
    )
    parser.add_argument(
        "--exit-when-done", action="store_true", help="--train: stop once the trials end"
    )


if __name__ == "__main__":
    raise SystemExit(
        run_service("learner", __doc__.splitlines()[0], main, add_service_arguments=add_arguments)
    )

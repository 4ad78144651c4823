"""A :class:`manta.control.vehicle.Vehicle` over Zenoh: the running controller and its autopilot.

The learner's trials (``manta.control.learner.Learner``) drive this exactly as
they drive the in-process simulator:

- ``apply(action)`` publishes the action on ``vehicle/override``
  (``services.policy_law``) answering the last state; the controller puts it on
  the MAVLink link at once and echoes it on ``vehicle/cmd`` with the moment it
  was sent; the observation returned is the first ``vehicle/state`` whose
  telemetry arrived after that moment, i.e. after the autopilot held the action
  for one control period.
- ``reset(pose)``: on the simulator, through its side channel
  ``manta/<v>/sim/reset`` (the plant is put at rest at the pose and the
  autopilot reboots), then the mode is set and the vehicle armed through
  ``vehicle/request``; on a real vehicle (nobody answers ``sim/reset``), it is
  flown there with the PD law through ``apply`` until it is at rest at the pose.

| key (under ``manta/<vehicle>/``) | type | does |
|---|---|---|
| ``vehicle/state`` | manta.VehicleState | subscribes: the observations |
| ``vehicle/cmd`` | manta.ControlCommand | subscribes: the override's echo (when it was sent) |
| ``vehicle/override`` | manta.ControlCommand | publishes each action |
| ``vehicle/request`` | VehicleRequest -> VehicleReply | asks: set mode, arm |
| ``sim/reset`` | VehicleState -> VehicleReply | asks: put the simulator at a pose |

Observations come from the controller's own state message through
``manta.control.vehicle.observation_from_state``, the function the in-process
path uses on the simulator's state. ``time_s`` is the autopilot's clock since
the reset.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

import numpy as np
import zenoh

from manta import msgs
from manta import msgs_convert as convert
from manta.control.pd import PDController, PDParams
from manta.control.references import Reference
from manta.control.vehicle import (
    CHANNELS_BY_MODE,
    CONTROL_PERIOD_S,
    Observation,
    check_action,
    observation_from_state,
    wrap_angle,
)
from manta.model import frames
from services.policy_law import OVERRIDE_LAW
from services.session import Service

RESET_METHODS = ("auto", "sim", "fly")
#: Echoes kept for matching (a few seconds at 50 Hz).
_MAX_ECHOES = 256


@dataclass(frozen=True)
class LiveVehicleConfig:
    """How the live adapter drives and resets the vehicle.

    mode: the autopilot mode of the trials ("STABILIZE" or "MANUAL").
    control_period_s: the controller's period (its telemetry rate), 0.02 s.
    reset: "sim" (the simulator's ``sim/reset``), "fly" (PD to the pose), or
    "auto" ("sim" when a simulator answers, else "fly").
    state_timeout_s: longest wait for an echo or a state before the trial fails.
    request_timeout_s: longest wait for ``sim/reset`` / ``vehicle/request`` replies.
    fly_timeout_s: longest flight to a reset pose.
    arrive_position_m, arrive_yaw_rad, arrive_speed: "at rest at the pose" for
    a flown reset (speed in m/s and rad/s).
    """

    mode: str = "STABILIZE"
    control_period_s: float = CONTROL_PERIOD_S
    reset: str = "auto"
    state_timeout_s: float = 1.0
    request_timeout_s: float = 5.0
    fly_timeout_s: float = 60.0
    arrive_position_m: float = 0.05
    arrive_yaw_rad: float = 0.05
    arrive_speed: float = 0.03

    def __post_init__(self) -> None:
        if self.mode not in CHANNELS_BY_MODE:
            raise ValueError(f"mode must be one of {sorted(CHANNELS_BY_MODE)}, got {self.mode!r}")
        if self.reset not in RESET_METHODS:
            raise ValueError(f"reset must be one of {RESET_METHODS}, got {self.reset!r}")
        if not 0.001 <= self.control_period_s <= 1.0:
            raise ValueError(
                f"control_period_s must be in [0.001, 1] s, got {self.control_period_s}"
            )
        for name, low, high in (
            ("state_timeout_s", 0.05, 60.0),
            ("request_timeout_s", 0.1, 60.0),
            ("fly_timeout_s", 1.0, 3600.0),
            ("arrive_position_m", 1e-3, 5.0),
            ("arrive_yaw_rad", 1e-3, math.pi),
            ("arrive_speed", 1e-3, 5.0),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise ValueError(f"{name} must be in [{low}, {high}], got {value}")


class LiveVehicleError(RuntimeError):
    """The live vehicle did not do what a trial needs (no controller, not armed, ...)."""


def _vehicle_state_view(state: msgs.VehicleState) -> dict:
    """The fields ``observation_from_state`` reads, from a VehicleState (world z-up, FLU)."""
    q = state.orientation
    return {
        "position": convert.array3(state.position),
        "rpy": frames.quat_wxyz_to_euler((q.w, q.x, q.y, q.z)),
        "linear_velocity_body": convert.array3(state.linear_velocity),
        "angular_velocity_body": convert.array3(state.angular_velocity),
    }


class LiveVehicle:
    """:class:`~manta.control.vehicle.Vehicle` over a running controller (module docstring).

    Args:
        service: the Zenoh service it talks through (the learner's).
        config: a :class:`LiveVehicleConfig`.
    """

    def __init__(self, service: Service, config: LiveVehicleConfig | None = None) -> None:
        self.config = config or LiveVehicleConfig()
        self.mode = self.config.mode
        self.control_period_s = self.config.control_period_s
        self.service = service
        keys = service.keys
        self._keys = keys
        self._cond = threading.Condition()
        self._state: msgs.VehicleState | None = None
        self._echoes: dict[int, int] = {}
        self._current: msgs.VehicleState | None = None
        self._t0_ms = 0
        self.last_reset = ""
        #: actions held for more than one period (a late echo or state; the
        #: rollout's times show where): the GP's transitions there span two periods.
        self.late_periods = 0
        self._override = service.publisher(keys.vehicle_override, msgs.ControlCommand)
        service.subscribe(keys.vehicle_state, msgs.VehicleState, self._on_state)
        service.subscribe(keys.vehicle_cmd, msgs.ControlCommand, self._on_command)

    # -- Zenoh callbacks -------------------------------------------------------------
    def _on_state(self, _key, state: msgs.VehicleState) -> None:
        with self._cond:
            self._state = state
            self._cond.notify_all()

    def _on_command(self, _key, command: msgs.ControlCommand) -> None:
        if command.law != OVERRIDE_LAW:
            return
        with self._cond:
            self._echoes[command.state_stamp_ns] = command.header.stamp_ns
            while len(self._echoes) > _MAX_ECHOES:
                self._echoes.pop(next(iter(self._echoes)))
            self._cond.notify_all()

    # -- waiting ---------------------------------------------------------------------
    def _wait(self, predicate, timeout_s: float, what: str):
        with self._cond:
            if not self._cond.wait_for(predicate, timeout_s):
                raise LiveVehicleError(f"no {what} within {timeout_s:g} s")
            return predicate()

    def wait_for_state(self, after_ns: int = 0, timeout_s: float | None = None):
        """The latest ``vehicle/state`` whose telemetry arrived after ``after_ns``."""

        def fresh():
            state = self._state
            return state if state is not None and state.header.stamp_ns > after_ns else None

        return self._wait(
            fresh, timeout_s or self.config.state_timeout_s, f"vehicle/state after {after_ns}"
        )

    def _observation(self, state: msgs.VehicleState) -> Observation:
        self._current = state
        time_s = max(0, state.autopilot_time_ms - self._t0_ms) / 1000.0
        return observation_from_state(_vehicle_state_view(state), time_s)

    # -- Vehicle ---------------------------------------------------------------------
    def apply(self, action) -> Observation:
        action = check_action(action, self.mode)
        if self._current is None:
            raise LiveVehicleError("apply() before reset(): no state to answer")
        stamp = self._current.header.stamp_ns
        self._override.put(
            msgs.ControlCommand(
                header=self.service.next_header(),
                channels=action.tolist(),
                mode=self.mode,
                state_stamp_ns=stamp,
                law="live",
            )
        )
        sent_ns = self._wait(
            lambda: self._echoes.get(stamp),
            self.config.state_timeout_s,
            "echo of the override on vehicle/cmd (is the controller running, the vehicle armed, "
            f"in {self.mode}? the controller's log says why it refused)",
        )
        previous_ms = self._current.autopilot_time_ms
        obs = self._observation(self.wait_for_state(sent_ns))
        if (
            obs.time_s > 0
            and self._current.autopilot_time_ms - previous_ms > 1500 * self.control_period_s
        ):
            # a real-time slip: the action was held for more than one period
            self.late_periods += 1
        return obs

    def reset(self, pose) -> Observation:
        pose = np.asarray(pose, dtype=float)
        if pose.shape != (4,) or not np.all(np.isfinite(pose)):
            raise ValueError(f"pose must be 4 finite numbers (x, y, z, psi), got {pose}")
        method = self.config.reset
        if method in ("auto", "sim"):
            reply = self._sim_reset(pose)
            if reply is None and method == "sim":
                raise LiveVehicleError(f"no simulator answered {self._sim_reset_key}")
            if reply is not None and not reply.ok:
                raise LiveVehicleError(f"the simulator refused the reset: {reply.error}")
            method = "sim" if reply is not None else "fly"
        self.last_reset = method
        if method == "sim":
            # the autopilot rebooted: until the first state after it, _state is the old pose
            self._wait_near(pose[:3], self.config.request_timeout_s)
        self._ensure_armed()
        state = self.wait_for_state(self._state.header.stamp_ns)
        if method == "fly" or not self._at_rest(state, pose):
            # the teleport reboots the autopilot, and arming is an explicit request now
            # (issue 17): the buoyant vehicle rises while it is carried out, so it flies
            # back to the pose and settles, as a real vehicle's reset does; the flight's
            # real-time slips are not a trial's
            late = self.late_periods
            state = self._fly_to(pose)
            self.late_periods = late
        self._t0_ms = state.autopilot_time_ms
        return self._observation(state)

    # -- reset helpers ---------------------------------------------------------------
    @property
    def _sim_reset_key(self) -> str:
        return "/".join(("manta", self._keys.vehicle, "sim", "reset"))

    def _get(self, key: str, request, reply_type):
        payload, encoding = msgs.encode(request)
        replies = self.service.session.get(
            key,
            payload=payload,
            encoding=zenoh.Encoding(encoding),
            timeout=self.config.request_timeout_s,
        )
        for reply in replies:
            if reply.ok is not None:
                return msgs.decode(
                    reply.ok.payload.to_bytes(), str(reply.ok.encoding), expected=reply_type
                )
        return None

    def _sim_reset(self, pose: np.ndarray) -> msgs.VehicleReply | None:
        w, x, y, z = frames.euler_to_quat_wxyz((0.0, 0.0, float(pose[3]))).tolist()
        request = msgs.VehicleState(
            header=self.service.next_header(),
            position=convert.vec3(pose[:3]),
            orientation=msgs.Quaternion(w=w, x=x, y=y, z=z),
        )
        return self._get(self._sim_reset_key, request, msgs.VehicleReply)

    def _wait_near(self, position: np.ndarray, timeout_s: float) -> msgs.VehicleState:
        def near():
            state = self._state
            if state is None:
                return None
            gap = np.linalg.norm(convert.array3(state.position) - position)
            return state if gap < 0.25 else None

        return self._wait(near, timeout_s, f"vehicle/state near {position.round(3).tolist()}")

    def _ensure_armed(self) -> None:
        state = self.wait_for_state(0, self.config.request_timeout_s)
        if state.armed and state.mode == self.mode:
            return
        for action, mode in (
            (msgs.VehicleRequest.SET_MODE, self.mode),
            (msgs.VehicleRequest.ARM, ""),
        ):
            request = msgs.VehicleRequest(
                header=self.service.next_header(), action=action, mode=mode
            )
            reply = self._get(self._keys.vehicle_request, request, msgs.VehicleReply)
            if reply is None or not reply.ok:
                error = reply.error if reply is not None else "no controller answered"
                name = msgs.VehicleRequest.Action.Name(action)
                raise LiveVehicleError(f"{name} {mode}: {error}".replace("  ", " "))
        self.wait_for_state(self._state.header.stamp_ns)

    def _at_rest(self, state: msgs.VehicleState, pose: np.ndarray) -> bool:
        obs = self._observation(state)
        c = self.config
        return (
            float(np.linalg.norm(obs.pose[:3] - pose[:3])) <= c.arrive_position_m
            and abs(float(wrap_angle(obs.pose[3] - pose[3]))) <= c.arrive_yaw_rad
            and float(np.max(np.abs(obs.nu))) <= c.arrive_speed
        )

    def _fly_to(self, pose: np.ndarray) -> msgs.VehicleState:
        """PD through ``apply`` until at rest at the pose (a real vehicle's reset)."""
        pd = PDController(PDParams(mode=self.mode))
        hold = Reference(np.vstack([pose, pose]), np.zeros((2, 4)), name="reset")
        c = self.config
        self._t0_ms = 0
        obs = self._observation(self.wait_for_state(0))
        deadline = time.monotonic() + c.fly_timeout_s
        while time.monotonic() < deadline:
            position_gap = float(np.linalg.norm(obs.pose[:3] - pose[:3]))
            yaw_gap = abs(float(wrap_angle(obs.pose[3] - pose[3])))
            speed = float(np.max(np.abs(obs.nu)))
            if (
                position_gap <= c.arrive_position_m
                and yaw_gap <= c.arrive_yaw_rad
                and speed <= c.arrive_speed
            ):
                return self._current
            obs = self.apply(pd.act(obs, hold, 0))
        self.service.log(
            logging.WARNING, f"reset flight to {pose.round(3).tolist()} timed out; starting here"
        )
        return self._current

"""Every Zenoh key expression of the stack, under ``manta/<vehicle>/...``, in one place:
names only (wire-level, like ``manta.msgs``), shared by the services and the simulator.

| key (under ``manta/<vehicle>/``) | type | who |
|---|---|---|
| ``vehicle/state`` | manta.VehicleState | controller publishes (50 Hz) |
| ``vehicle/cmd`` | manta.ControlCommand | controller publishes what it sent |
| ``vehicle/override`` | manta.ControlCommand | learner (live trial); controller sends it |
| ``vehicle/pose`` | foxglove.PoseInFrame | controller (for Foxglove/Rerun) |
| ``vehicle/tf`` | foxglove.FrameTransform | controller (world -> base_link) |
| ``vehicle/request`` | VehicleRequest -> VehicleReply | controller serves (arm, mode) |
| ``plan/request`` | PlanRequest -> PlanReply | planner serves |
| ``plan/active`` | manta.Plan | planner publishes; controller, monitor follow |
| ``plan/corridor`` | manta.Corridor | planner publishes |
| ``map/update`` | manta.MapUpdate | simulator / operator; planner, monitor follow |
| ``monitor/status`` | manta.MonitorStatus | monitor publishes |
| ``monitor/decision`` | manta.MonitorDecision | planner publishes each Layer-3 decision |
| ``learner/policy`` | manta.Policy | learner publishes; controller follows |
| ``learner/trial`` | manta.TrialRecord | learner publishes |
| ``scene/map`` | foxglove.SceneUpdate | planner publishes the map it plans on |
| ``map/current`` | manta.Map | planner publishes the map it plans on (``manta view`` draws it) |
| ``alive/<service>`` | liveliness token | every service |
| ``heartbeat/<service>`` | manta.Heartbeat | every service (2 Hz) |
| ``log/<service>`` | foxglove.Log | every service |
| ``events`` | manta.ServiceEvent | supervisor and services |
"""

from __future__ import annotations

from dataclasses import dataclass

ROOT = "manta"
# Characters Zenoh gives a meaning to inside a key chunk; a name may not hold them.
_RESERVED = set("/*$?#@ ")


def check_name(field: str, value: str) -> str:
    """A vehicle or service name: a non-empty single key chunk; ValueError naming the field."""
    if not value or any(ch in _RESERVED for ch in value):
        raise ValueError(
            f"{field} must be a non-empty name without any of '/*$?#@ ' (got {value!r})"
        )
    return value


@dataclass(frozen=True)
class Keys:
    """The key expressions of one vehicle's stack."""

    vehicle: str = "sim"

    def __post_init__(self) -> None:
        check_name("vehicle", self.vehicle)

    def _key(self, *parts: str) -> str:
        return "/".join((ROOT, self.vehicle, *parts))

    @property
    def everything(self) -> str:
        return self._key("**")

    @property
    def vehicle_state(self) -> str:
        return self._key("vehicle", "state")

    @property
    def vehicle_cmd(self) -> str:
        return self._key("vehicle", "cmd")

    @property
    def vehicle_override(self) -> str:
        return self._key("vehicle", "override")

    @property
    def vehicle_pose(self) -> str:
        return self._key("vehicle", "pose")

    @property
    def vehicle_tf(self) -> str:
        return self._key("vehicle", "tf")

    @property
    def vehicle_request(self) -> str:
        return self._key("vehicle", "request")

    @property
    def plan_request(self) -> str:
        return self._key("plan", "request")

    @property
    def plan_active(self) -> str:
        return self._key("plan", "active")

    @property
    def plan_corridor(self) -> str:
        return self._key("plan", "corridor")

    @property
    def map_update(self) -> str:
        return self._key("map", "update")

    @property
    def map_current(self) -> str:
        return self._key("map", "current")

    @property
    def monitor_status(self) -> str:
        return self._key("monitor", "status")

    @property
    def monitor_decision(self) -> str:
        return self._key("monitor", "decision")

    @property
    def learner_policy(self) -> str:
        return self._key("learner", "policy")

    @property
    def learner_trial(self) -> str:
        return self._key("learner", "trial")

    @property
    def scene_map(self) -> str:
        return self._key("scene", "map")

    @property
    def events(self) -> str:
        return self._key("events")

    def alive(self, service: str = "*") -> str:
        return self._key("alive", service if service == "*" else check_name("service", service))

    def heartbeat(self, service: str = "*") -> str:
        return self._key("heartbeat", service if service == "*" else check_name("service", service))

    def log(self, service: str = "*") -> str:
        return self._key("log", service if service == "*" else check_name("service", service))

    def service_of(self, key: str) -> str:
        """The service name at the end of an ``alive/``, ``heartbeat/`` or ``log/`` key."""
        return str(key).rsplit("/", 1)[-1]

"""The live control loop under load: state-to-command latency and messages dropped per key.

Runs the simulator (``python -m sim_bridge``) and the controller as their own
processes, the controller a Zenoh peer of this process's session, arms the
vehicle in STABILIZE and gives it a circle to fly, then for ``duration_s``
records, from every ``vehicle/cmd``:

- ``state_to_command``: ``header.stamp_ns - state_stamp_ns``, from the moment
  the controller received the ATTITUDE it computed from to the moment the
  command was on the MAVLink link (both the controller's CLOCK_MONOTONIC);
- ``command_delivery``: from that stamp to this process receiving the sample
  over Zenoh (the same host's CLOCK_MONOTONIC);

and, per key under ``manta/<vehicle>/**``, messages received and dropped (gaps
in the publisher's sequence attachment).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import zenoh

from manta import msgs
from manta.keys import Keys
from services.session import ZenohProfile, sequence_of

AIM_P99_MS = 2.0


@dataclass(frozen=True)
class RuntimeBenchConfig:
    """duration_s: measured time after warmup_s. radius_m / period_s: the circle flown.
    arm: the controller also reads the simulated Alpha 5 over Reach every period.
    realtime_priority: the controller's ``--realtime-priority`` (0 = default scheduler)."""

    duration_s: float = 120.0
    warmup_s: float = 5.0
    radius_m: float = 1.0
    circle_period_s: float = 60.0
    vehicle: str = "bench"
    arm: bool = False
    realtime_priority: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.realtime_priority, bool) or not 0 <= self.realtime_priority <= 99:
            raise ValueError(
                f"realtime_priority must be an integer in [0, 99] (got {self.realtime_priority})"
            )
        if not 1.0 <= self.duration_s <= 3600.0:
            raise ValueError(f"duration_s must be in [1, 3600] s (got {self.duration_s})")
        if not 0.0 <= self.warmup_s <= 60.0:
            raise ValueError(f"warmup_s must be in [0, 60] s (got {self.warmup_s})")
        if not 0.1 <= self.radius_m <= 10.0:
            raise ValueError(f"radius_m must be in [0.1, 10] m (got {self.radius_m})")
        if not 5.0 <= self.circle_period_s <= 600.0:
            raise ValueError(f"circle_period_s must be in [5, 600] s (got {self.circle_period_s})")


def _free_port() -> int:
    import socket

    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _free_udp_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def circle_plan(start: np.ndarray, config: RuntimeBenchConfig, duration_s: float) -> msgs.Plan:
    """A horizontal circle through ``start``, flown at constant speed, 10 points a second."""
    plan = msgs.Plan(plan_id=1, planner="bench_circle")
    centre = start - np.array([config.radius_m, 0.0, 0.0])
    omega = 2.0 * np.pi / config.circle_period_s
    for t in np.arange(0.0, duration_s, 0.1):
        angle = omega * t
        x = centre[0] + config.radius_m * np.cos(angle)
        y = centre[1] + config.radius_m * np.sin(angle)
        plan.points.add(
            t=float(t), position=msgs.Vector3(x=x, y=y, z=start[2]), yaw=float(angle + np.pi / 2)
        )
    return plan


class _Observer:
    def __init__(self, session, keys: Keys) -> None:
        self.lock = threading.Lock()
        self.measuring = False
        self.latency_ns: list[int] = []
        self.delivery_ns: list[int] = []
        self.received: dict[str, int] = {}
        self.dropped: dict[str, int] = {}
        self.last_sequence: dict[str, int] = {}
        self.last_state: msgs.VehicleState | None = None
        self.keys = keys
        self._sub = session.declare_subscriber(keys.everything, self._on_sample)

    def _on_sample(self, sample) -> None:
        now = time.monotonic_ns()
        key = str(sample.key_expr)
        sequence = sequence_of(sample)
        with self.lock:
            if key == self.keys.vehicle_state:
                self.last_state = msgs.VehicleState.FromString(sample.payload.to_bytes())
            if not self.measuring:
                if sequence is not None:
                    self.last_sequence[key] = sequence
                return
            self.received[key] = self.received.get(key, 0) + 1
            if sequence is not None:
                last = self.last_sequence.get(key)
                if last is not None and sequence > last + 1:
                    self.dropped[key] = self.dropped.get(key, 0) + sequence - last - 1
                self.last_sequence[key] = sequence
            if key == self.keys.vehicle_cmd:
                command = msgs.ControlCommand.FromString(sample.payload.to_bytes())
                if not command.holding and command.state_stamp_ns:
                    self.latency_ns.append(command.header.stamp_ns - command.state_stamp_ns)
                    self.delivery_ns.append(now - command.header.stamp_ns)

    def close(self) -> None:
        self._sub.undeclare()


def _stats_ms(values_ns: list[int]) -> dict:
    if not values_ns:
        return {"count": 0}
    ms = np.asarray(values_ns, dtype=float) * 1e-6
    return {
        "count": int(ms.size),
        "median_ms": float(np.median(ms)),
        "p90_ms": float(np.percentile(ms, 90)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


def run_benchmark(config: RuntimeBenchConfig, progress=print) -> dict:
    """Run the loop for ``config.duration_s`` and return the figures (see the module doc)."""
    keys = Keys(config.vehicle)
    hub = f"tcp/127.0.0.1:{_free_port()}"
    mavlink_port = _free_port()
    # Its own Reach port (or none): a stack running beside the benchmark keeps 6789.
    reach = f"127.0.0.1:{_free_udp_port()}" if config.arm else ""
    session = zenoh.open(ZenohProfile.hub(hub).to_config())
    processes: list[subprocess.Popen] = []
    observer = None
    try:
        processes.append(
            subprocess.Popen(
                [sys.executable, "-m", "sim_bridge", "--tcp", f"127.0.0.1:{mavlink_port}",
                 "--udp-client", "", "--reach-udp", reach],
                stdout=subprocess.DEVNULL,
            )
        )  # fmt: skip
        observer = _Observer(session, keys)
        processes.append(
            subprocess.Popen(
                [sys.executable, "-m", "services.controller", "--vehicle", config.vehicle,
                 *ZenohProfile(connect=(hub,)).to_args(),
                 "--mavlink", f"tcp:127.0.0.1:{mavlink_port}", "--arm", "STABILIZE",
                 "--reach-udp", reach, "--realtime-priority", str(config.realtime_priority)],
                stdout=subprocess.DEVNULL,
            )
        )  # fmt: skip
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            with observer.lock:
                state = observer.last_state
            if state is not None and state.armed and state.position_valid:
                break
            if any(p.poll() is not None for p in processes):
                raise RuntimeError("the simulator or the controller exited during start-up")
            time.sleep(0.1)
        else:
            raise RuntimeError("the vehicle did not arm within 60 s")
        start = np.array([state.position.x, state.position.y, state.position.z])
        plan = circle_plan(start, config, config.warmup_s + config.duration_s + 5.0)
        payload, encoding = msgs.encode(plan)
        session.put(keys.plan_active, payload, encoding=encoding)
        progress(f"armed; flying a {config.radius_m} m circle, warm-up {config.warmup_s} s")
        time.sleep(config.warmup_s)
        with observer.lock:
            observer.measuring = True
        measured_from = time.monotonic()
        next_report = measured_from + 10.0
        while time.monotonic() - measured_from < config.duration_s:
            if any(p.poll() is not None for p in processes):
                raise RuntimeError("the simulator or the controller exited during the run")
            time.sleep(0.2)
            if time.monotonic() >= next_report:
                next_report += 10.0
                with observer.lock:
                    n = len(observer.latency_ns)
                progress(f"  {time.monotonic() - measured_from:5.0f} s: {n} commands")
        with observer.lock:
            observer.measuring = False
            elapsed = time.monotonic() - measured_from
            latency, delivery = list(observer.latency_ns), list(observer.delivery_ns)
            received, dropped = dict(observer.received), dict(observer.dropped)
    finally:
        if observer is not None:
            observer.close()
        for process in reversed(processes):
            if process.poll() is None:
                process.send_signal(2)  # SIGINT: each closes its session and link
                try:
                    process.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait(timeout=5)
        session.close()
    state_to_command = _stats_ms(latency)
    return {
        "config": asdict(config),
        "duration_s": elapsed,
        "command_rate_hz": len(latency) / elapsed if elapsed > 0 else 0.0,
        "state_to_command": state_to_command,
        "command_delivery": _stats_ms(delivery),
        "aim_p99_ms": AIM_P99_MS,
        "meets_aim": bool(state_to_command.get("p99_ms", np.inf) < AIM_P99_MS),
        "received_per_key": {k.split("/", 2)[2]: v for k, v in sorted(received.items())},
        "dropped_per_key": {k.split("/", 2)[2]: dropped.get(k, 0) for k in sorted(received)},
        "dropped_total": int(sum(dropped.values())),
    }


def write_report(result: dict, out: Path) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    path = out / "runtime.json"
    path.write_text(json.dumps(result, indent=2) + "\n")
    return path

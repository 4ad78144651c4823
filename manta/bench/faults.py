"""``manta bench faults``: break the live stack on purpose and time what the supervisor does.

Runs a copy of a supervisor profile (default ``sim``: simulator, controller,
planner, monitor, learner, recorder) on free loopback ports, joins as a Zenoh
client of its hub, and for each service in turn:

| case | fault | measured |
|---|---|---|
| ``kill`` | SIGKILL | detected (the supervisor's event), back (its new token) |
| ``hang`` | SIGSTOP (TCP stays open, token kept until the lease) | detected, back |
| ``hang+spoof`` | SIGSTOP the planner while another process publishes its heartbeat | same |

then the recorder's data lost to a SIGKILL (its file repaired by the next
recorder, the last message against the kill time), a flood of 1000 empty plan
requests and 50 oversize map updates (log lines per reason, still serving),
a second supervisor for the same vehicle (refused?), and the supervisor
itself SIGKILLed (children left after 5 s). Writes ``<out>/faults.md`` (the
table) and ``<out>/faults.csv``. Times are wall-clock seconds on this machine,
from the fault to the supervisor's event / the new token.

The copy sets ``stable_after_s`` to ``--stable`` so a service that ran that
long is restarted at once (the shipped profiles use 10 s).
"""

from __future__ import annotations

import csv
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path

CASES = ("kill", "hang")


def add_arguments(parser) -> None:
    parser.add_argument("--profile", default="sim", help="profile to break (deploy/profiles)")
    parser.add_argument(
        "--services", default="", help="comma-separated services to fault (default: all)"
    )
    parser.add_argument(
        "--stable", type=float, default=3.0, help="stable_after_s of the profile copy, s"
    )
    parser.add_argument(
        "--work", default=None, help="folder for the stack's logs and recordings (default: a temp)"
    )


@dataclass
class FaultRow:
    case: str
    service: str
    detected_s: float | None
    back_s: float | None
    up_s: float | None
    data_lost_s: float | None
    decision: str


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def profile_copy(profile_name: str, out: Path, stable_s: float) -> tuple[Path, str, str]:
    """The profile on free ports, logging and recording under ``out``: (path, vehicle, hub)."""
    from services.supervisor import PROFILE_DIR

    source = Path(profile_name)
    if source.suffix != ".toml":
        source = PROFILE_DIR / f"{profile_name}.toml"
    text = source.read_text()
    vehicle = f"faults{os.getpid()}"
    hub = f"tcp/127.0.0.1:{_free_port()}"
    for port in sorted(set(re.findall(r"127\.0\.0\.1:(\d{4,5})", text))):
        text = text.replace(f"127.0.0.1:{port}", f"127.0.0.1:{_free_port()}")
    text = re.sub(r'(?m)^vehicle = ".*"$', f'vehicle = "{vehicle}"', text)
    text = re.sub(r'(?m)^hub = ".*"$', f'hub = "{hub}"', text)
    text = re.sub(r'(?m)^log_dir = ".*"$', f'log_dir = "{out / "logs"}"', text)
    text = text.replace('"--out", "recordings"', f'"--out", "{out / "recordings"}"')
    text = f"stable_after_s = {stable_s}\n" + text
    path = out / f"{source.stem}-faults.toml"
    path.write_text(text)
    return path, vehicle, hub


class Watch:
    """Tokens and supervisor events of the stack, time-stamped as they arrive."""

    def __init__(self, session, vehicle: str) -> None:
        from manta import msgs

        self.session = session
        self.vehicle = vehicle
        self.tokens: list[tuple[float, str, str]] = []  # (t, name, PUT/DELETE)
        self.events: list[tuple[float, str]] = []
        self._lock = threading.Lock()

        def on_token(sample) -> None:
            name = str(sample.key_expr).rsplit("/", 1)[-1]
            kind = "PUT" if sample.kind == sample.kind.PUT else "DELETE"
            with self._lock:
                self.tokens.append((time.monotonic(), name, kind))

        def on_event(sample) -> None:
            try:
                event = msgs.decode(sample.payload.to_bytes(), str(sample.encoding))
            except ValueError:
                return
            if event.service == "supervisor":
                with self._lock:
                    self.events.append((time.monotonic(), event.text))

        self._subs = [
            session.liveliness().declare_subscriber(
                f"manta/{vehicle}/alive/*", on_token, history=True
            ),
            session.declare_subscriber(f"manta/{vehicle}/events", on_event),
        ]

    def status(self):
        from manta import msgs

        for reply in self.session.get(f"manta/{self.vehicle}/supervisor/status", timeout=2.0):
            if reply.ok is not None:
                return msgs.decode(reply.ok.payload.to_bytes(), str(reply.ok.encoding))
        return None

    def first_event(self, after: float, name: str, words: tuple[str, ...]):
        with self._lock:
            for t, text in self.events:
                if t >= after and text.startswith(name + " ") and any(w in text for w in words):
                    return t, text
        return None

    def back_at(self, after: float, name: str) -> float | None:
        """The first PUT of the service's token after a DELETE, both after ``after``."""
        deleted = False
        with self._lock:
            for t, token, kind in self.tokens:
                if t < after or token != name:
                    continue
                if kind == "DELETE":
                    deleted = True
                elif deleted:
                    return t
        return None

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()


def _wait(predicate, timeout_s: float, period_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(period_s)
    return bool(predicate())


def _all_running(watch: Watch) -> bool:
    status = watch.status()
    if status is None:
        return False
    return all(s.state == "running" and s.alive and s.pid > 0 for s in status.services)


def _settle(watch: Watch, stable_s: float, timeout_s: float = 120.0) -> None:
    if not _wait(lambda: _all_running(watch), timeout_s, 0.2):
        raise RuntimeError(f"the stack did not come back within {timeout_s} s: {watch.status()}")
    # Stable (so the next restart is immediate), and the warm standbys (started 1 s
    # after each child is up) have had time for their imports.
    time.sleep(stable_s + 2.5)


def how_started(log_path: Path) -> str:
    """How the latest start in a service's log came about: warm standby or cold."""
    from services.supervisor import STANDBY_COLD_LINE, STANDBY_LOG_LINE

    text = log_path.read_text(errors="replace") if log_path.is_file() else ""
    last = text.rsplit("--- start ", 1)[-1]
    if STANDBY_LOG_LINE not in last.split("\n", 1)[0]:
        return "cold start"
    return "cold start: code changed" if STANDBY_COLD_LINE in last else "warm standby"


def fault(watch: Watch, name: str, case: str, spoof=None, log_dir: Path | None = None) -> FaultRow:
    from manta import msgs

    status = watch.status()
    pid = next(s.pid for s in status.services if s.name == name)
    sig = signal.SIGKILL if case == "kill" else signal.SIGSTOP
    t0 = time.monotonic()
    os.kill(pid, sig)
    stop_spoof = threading.Event()
    spoofer = None
    if spoof is not None:
        publisher = watch.session.declare_publisher(f"manta/{watch.vehicle}/heartbeat/{name}")

        def spoof_loop() -> None:
            count = 1 << 20
            while not stop_spoof.is_set():
                count += 1
                payload, encoding = msgs.encode(msgs.Heartbeat(service=name, pid=pid, count=count))
                attachment = count.to_bytes(8, "little") + os.urandom(16)
                publisher.put(payload, encoding=encoding, attachment=attachment)
                time.sleep(0.05)
            publisher.undeclare()

        spoofer = threading.Thread(target=spoof_loop, daemon=True)
        spoofer.start()
    try:
        _wait(lambda: watch.back_at(t0, name) is not None, 60.0)
    finally:
        stop_spoof.set()
        if spoofer is not None:
            spoofer.join(timeout=5)
        if sig == signal.SIGSTOP:
            try:
                os.kill(pid, signal.SIGCONT)
            except ProcessLookupError:
                pass
    _wait(lambda: watch.first_event(t0, name, ("is up",)) is not None, 60.0)
    detected = watch.first_event(t0, name, ("exited", "heartbeat", "token"))
    back = watch.back_at(t0, name)
    up = watch.first_event(t0, name, ("is up",))
    decision = detected[1] if detected else "not detected"
    decision = re.sub(r"\s+", " ", decision)
    if log_dir is not None:
        decision += f"; {how_started(log_dir / f'{name}.log')}"
    return FaultRow(
        case=case + ("+spoof" if spoof else ""),
        service=name,
        detected_s=round(detected[0] - t0, 3) if detected else None,
        back_s=round(back - t0, 3) if back else None,
        up_s=round(up[0] - t0, 3) if up else None,
        data_lost_s=None,
        decision=decision,
    )


def recorder_loss(watch: Watch, out: Path) -> FaultRow:
    """SIGKILL the recorder; its file, repaired by the next one, against the kill time."""
    from services.recorder import is_indexed, read_recording

    folder = out / "recordings"
    before = set(folder.glob("*.mcap"))
    status = watch.status()
    pid = next(s.pid for s in status.services if s.name == "recorder")
    # The file it writes is the newest one there.
    current = max(before, key=lambda p: p.stat().st_mtime)
    t0 = time.monotonic()
    killed_at = time.time_ns()
    os.kill(pid, signal.SIGKILL)
    _wait(lambda: watch.back_at(t0, "recorder") is not None, 60.0)
    _wait(lambda: is_indexed(current), 30.0)
    records, complete = read_recording(current)
    last = max((r.log_time for r in records), default=0)
    back = watch.back_at(t0, "recorder")
    return FaultRow(
        case="kill (data)",
        service="recorder",
        detected_s=None,
        back_s=round(back - t0, 3) if back else None,
        up_s=None,
        data_lost_s=round((killed_at - last) / 1e9, 3) if last else None,
        decision=f"file repaired: {complete and is_indexed(current)}, {len(records)} messages",
    )


def flood(watch: Watch, out: Path) -> FaultRow:
    from manta import msgs
    from services.planner import MAX_PRIMITIVES

    key = f"manta/{watch.vehicle}/plan/request"
    payload, encoding = msgs.encode(msgs.PlanRequest())
    errors = 0
    t0 = time.monotonic()
    for _ in range(1000):
        for reply in watch.session.get(key, payload=payload, encoding=encoding, timeout=5.0):
            if reply.ok is not None:
                answer = msgs.decode(reply.ok.payload.to_bytes(), str(reply.ok.encoding))
                errors += not answer.ok
    big = msgs.MapUpdate(map=msgs.Map(version=7))
    for i in range(MAX_PRIMITIVES + 1):
        big.map.primitives.add(kind=msgs.Primitive.SPHERE, name=f"s{i}", radius=0.1)
    big_payload, big_encoding = msgs.encode(big)
    publisher = watch.session.declare_publisher(f"manta/{watch.vehicle}/map/update")
    _wait(lambda: publisher.matching_status.matching, 10.0)
    for _ in range(50):
        publisher.put(big_payload, encoding=big_encoding)
    publisher.undeclare()
    elapsed = time.monotonic() - t0
    log_path = out / "logs" / "planner.log"
    _wait(lambda: f"holds {MAX_PRIMITIVES + 1}" in log_path.read_text(errors="replace"), 20.0)
    time.sleep(1.0)
    log = log_path.read_text(errors="replace")
    empty_lines = log.count("start must be set")
    big_lines = log.count(f"holds {MAX_PRIMITIVES + 1} primitives")
    return FaultRow(
        case="flood",
        service="planner",
        detected_s=None,
        back_s=None,
        up_s=None,
        data_lost_s=None,
        decision=(
            f"1000 empty requests: {errors} error replies, {empty_lines} log line(s); "
            f"50 maps of {MAX_PRIMITIVES + 1} primitives: {big_lines} log line(s); "
            f"{elapsed:.1f} s"
        ),
    )


def second_supervisor(profile_path: Path) -> FaultRow:
    result = subprocess.run(
        [sys.executable, "-m", "services.supervisor", "--profile", str(profile_path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    line = (result.stderr.strip().splitlines() or [""])[-1]
    return FaultRow(
        case="second supervisor",
        service="supervisor",
        detected_s=None,
        back_s=None,
        up_s=None,
        data_lost_s=None,
        decision=f"exit {result.returncode}: {line[:160]}",
    )


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stream:
            return stream.read().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def _children_of(parent: int) -> list[int]:
    """Pids whose parent is ``parent`` (services and their warm standbys)."""
    out = []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as stream:
                    if int(stream.read().rsplit(")", 1)[1].split()[1]) == parent:
                        out.append(int(entry))
            except (OSError, ValueError, IndexError):
                pass
    return out


def kill_supervisor(watch: Watch, supervisor: subprocess.Popen) -> FaultRow:
    pids = _children_of(supervisor.pid)
    t0 = time.monotonic()
    supervisor.kill()
    supervisor.wait(timeout=10)
    _wait(lambda: not any(_running(pid) for pid in pids), 5.0)
    left = [pid for pid in pids if _running(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    return FaultRow(
        case="kill",
        service="supervisor",
        detected_s=None,
        back_s=None,
        up_s=None,
        data_lost_s=None,
        decision=(
            f"{len(pids)} child processes (services and standbys), {len(left)} left after 5 s "
            f"(all gone after {time.monotonic() - t0:.2f} s)"
            if not left
            else f"{len(left)} orphans: {left}"
        ),
    )


def write_report(rows: list[FaultRow], out: Path, command: str) -> Path:
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "faults.csv", "w", newline="") as stream:
        writer = csv.DictWriter(stream, fieldnames=list(asdict(rows[0])))
        writer.writeheader()
        for row in rows:
            writer.writerow(asdict(row))

    def cell(value) -> str:
        return "-" if value is None else f"{value:.3f}" if isinstance(value, float) else str(value)

    lines = [
        "# Fault table (`manta bench faults`)",
        "",
        f"Command: `{command}`; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
        f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}.",
        "detected / back / up: seconds from the fault to the supervisor's event / to the "
        "service's new liveliness token / to its loop running (the supervisor's 'is up' "
        "event: a signed heartbeat in state running); data lost: kill time minus the last recorded "
        "message. Aims (issue 17): back <= 1.0 s after a SIGKILL, a hang detected "
        "<= 1.5 s, recording loss <= 0.5 s, no orphans. Not run here: the 60 s MAVLink "
        "link cut (the controller's link thread, another part of issue 17).",
        "",
        "| case | service | detected s | back s | up s | data lost s | decision |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row.case} | {row.service} | {cell(row.detected_s)} | {cell(row.back_s)} | "
            f"{cell(row.up_s)} | "
            f"{cell(row.data_lost_s)} | {row.decision.replace('|', '/')} |"
        )
    path = out / "faults.md"
    path.write_text("\n".join(lines) + "\n")
    return path


def run(args) -> int:
    import tempfile

    import zenoh

    from services.session import ZenohProfile

    report_dir = Path(args.out).resolve()
    out = Path(args.work or tempfile.mkdtemp(prefix="manta-faults-")).resolve()
    out.mkdir(parents=True, exist_ok=True)
    print(f"manta bench faults: stack logs and recordings in {out}", flush=True)
    profile_path, vehicle, hub = profile_copy(args.profile, out, args.stable)
    supervisor = subprocess.Popen(
        [sys.executable, "-m", "services.supervisor", "--profile", str(profile_path)],
        stdout=open(out / "supervisor.out", "w"),  # noqa: SIM115 - lives as long as it
        stderr=subprocess.STDOUT,
    )
    rows: list[FaultRow] = []
    session = watch = None
    try:
        client = ZenohProfile(mode="client", listen=(), connect=(hub,)).to_config()
        if not _wait(lambda: _try_open(client) is not None, 60.0, 0.2):
            raise RuntimeError("the supervisor's hub never listened")
        session = zenoh.open(client)
        watch = Watch(session, vehicle)
        _settle(watch, args.stable)
        names = [s.name for s in watch.status().services]
        if args.services:
            names = [n for n in names if n in args.services.split(",")]
        for name in names:
            for case in CASES:
                row = fault(watch, name, case, log_dir=out / "logs")
                print(
                    f"{row.case:<12}{row.service:<12}{row.detected_s}  {row.back_s}  {row.up_s}  "
                    f"{row.decision}",
                    flush=True,
                )
                rows.append(row)
                _settle(watch, args.stable)
        if "planner" in names:
            rows.append(fault(watch, "planner", "hang", spoof=True, log_dir=out / "logs"))
            _settle(watch, args.stable)
            rows.append(flood(watch, out))
        if "recorder" in names:
            rows.append(recorder_loss(watch, out))
            _settle(watch, args.stable)
        rows.append(second_supervisor(profile_path))
        rows.append(kill_supervisor(watch, supervisor))
    finally:
        if watch is not None:
            watch.close()
        if session is not None:
            session.close()
        if supervisor.poll() is None:
            supervisor.send_signal(signal.SIGINT)
            supervisor.wait(timeout=60)
    command = (
        "manta bench faults --out "
        + str(args.out)
        + (f" --services {args.services}" if args.services else "")
    )
    path = write_report(rows, report_dir, command)
    print(path.read_text())
    return 0


def _try_open(config):
    import zenoh

    try:
        session = zenoh.open(config)
    except zenoh.ZError:
        return None
    session.close()
    return True

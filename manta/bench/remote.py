"""``--planners zenoh``: benchmark runs served by planner replicas over Zenoh.

    # on each machine that lends cores (one replica, N worker processes):
    python -m manta.bench.remote serve --jobs 8 --listen tcp/0.0.0.0:7447
    # on the machine that holds the results:
    manta bench plan --planners zenoh --connect tcp/HOST:7447 --queries 120 --out DIR

A replica declares one queryable, ``manta/bench/plan/replica/<id>``, and answers two
requests, both JSON:

- an empty payload: ``{"id", "slots", "host", "methods"}``, so the harness finds every
  replica with one ``get("manta/bench/plan/replica/*")`` and learns how many runs each one
  takes at a time;
- ``{"method", "query", "seed"}`` (``query`` as ``Query.to_dict()``): the run's record, the
  same dict ``manta.bench.plan.run_one`` writes locally (the replica plans in a fresh
  worker process per run, as the local harness does), or a reply error naming what was
  wrong with the request.

The harness keeps at most ``slots`` runs in flight per replica, writes each record under
``OUT/runs/`` like a local run (so local and remote runs resume each other), and leaves a
run whose replica failed or timed out unwritten: the next invocation runs it again.
"""

from __future__ import annotations

import json
import os
import platform
import queue
import sys
import tempfile
import threading
import time
import uuid
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import zenoh

KEY_PREFIX = "manta/bench/plan/replica"
RUN_TIMEOUT_S = 900.0
"""Longest wait for one run's record; a run hitting the baselines' wall guard takes ~2 min."""
DISCOVERY_TIMEOUT_S = 3.0


def zenoh_config(listen=(), connect=()) -> zenoh.Config:
    """A peer configuration with explicit endpoints and no multicast scouting."""
    for name, endpoints in (("listen", listen), ("connect", connect)):
        for endpoint in endpoints:
            if "/" not in endpoint:
                raise ValueError(f"--{name}: expected 'tcp/HOST:PORT', got {endpoint!r}")
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps("peer"))
    config.insert_json5("listen/endpoints", json.dumps(list(listen)))
    config.insert_json5("connect/endpoints", json.dumps(list(connect)))
    config.insert_json5("scouting/multicast/enabled", "false")
    return config


def _check_request(request) -> tuple[str, dict, int]:
    from manta.bench.plan_run import ABLATIONS, METHODS

    if not isinstance(request, dict):
        raise ValueError("request: expected a JSON object with method, query, seed")
    method, query, seed = request.get("method"), request.get("query"), request.get("seed")
    base, _, variant = str(method).partition(":")
    if base not in METHODS or (variant and (base != "manta" or variant not in ABLATIONS)):
        raise ValueError(f"method: '{method}' unknown")
    if not isinstance(query, dict) or "id" not in query:
        raise ValueError("query: expected Query.to_dict()")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    return method, query, seed


class Replica:
    """One queryable serving runs with ``jobs`` fresh worker processes at a time."""

    def __init__(self, session: zenoh.Session, jobs: int, replica_id: str | None = None):
        import multiprocessing

        from manta.bench.plan_run import available_methods

        if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
            raise ValueError(f"jobs: must be an integer >= 1, got {jobs!r}")
        self.id = replica_id or f"{platform.node() or 'host'}-{os.getpid()}-{uuid.uuid4().hex[:6]}"
        self.jobs = jobs
        self.methods = available_methods()
        self.key = f"{KEY_PREFIX}/{self.id}"
        self.served = 0
        self._folder = tempfile.TemporaryDirectory(prefix="manta-replica-")
        context = multiprocessing.get_context("forkserver")
        self._pool = ProcessPoolExecutor(jobs, mp_context=context, max_tasks_per_child=1)
        self._lock = threading.Lock()
        self._queryable = session.declare_queryable(self.key, self._on_query)

    def info(self) -> dict:
        return {"id": self.id, "slots": self.jobs, "host": platform.node(), "methods": self.methods}

    def _on_query(self, query: zenoh.Query) -> None:
        payload = query.payload.to_bytes() if query.payload is not None else b""
        if not payload:
            query.reply(self.key, json.dumps(self.info()), encoding="application/json")
            return
        try:
            method, query_dict, seed = _check_request(json.loads(payload))
            if method.split(":")[0] not in self.methods:
                raise ValueError(f"method: '{method}' is not available on replica {self.id}")
        except (ValueError, json.JSONDecodeError) as error:
            query.reply_err(str(error))
            return
        from manta.bench.plan_run import run_one

        with self._lock:
            self.served += 1
            path = Path(self._folder.name) / f"{self.served}.json"
        future = self._pool.submit(run_one, method, query_dict, seed, str(path))

        # Replying from the pool's callback keeps Zenoh's thread free while the run plans;
        # leaving the query's context finalises it (the harness's get then completes).
        def done(f) -> None:
            with query:
                try:
                    record = f.result()
                    record["replica"] = self.id
                    query.reply(self.key, json.dumps(record), encoding="application/json")
                except Exception as error:  # the harness reruns what a replica could not serve
                    query.reply_err(f"replica {self.id}: {type(error).__name__}: {error}")

        future.add_done_callback(done)

    def close(self) -> None:
        self._queryable.undeclare()
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._folder.cleanup()


@dataclass(frozen=True)
class ReplicaInfo:
    id: str
    slots: int
    host: str
    methods: tuple[str, ...]


def discover(session: zenoh.Session, timeout: float = DISCOVERY_TIMEOUT_S) -> list[ReplicaInfo]:
    """Every replica that answers ``KEY_PREFIX/*`` within ``timeout``."""
    found = {}
    for reply in session.get(f"{KEY_PREFIX}/*", timeout=timeout):
        if reply.ok is None:
            continue
        info = json.loads(reply.ok.payload.to_bytes())
        found[info["id"]] = ReplicaInfo(
            info["id"], int(info["slots"]), info.get("host", ""), tuple(info["methods"])
        )
    return sorted(found.values(), key=lambda r: r.id)


def run_remote(session: zenoh.Session, todo, seed: int, log=print, wait_s: float = 10.0) -> int:
    """Serve ``todo`` [(method, query, path)] on the replicas; return the records written.

    Discovery is retried for ``wait_s`` seconds (replicas may still be starting).
    """
    from manta.bench.plan_run import fmt as _fmt
    from manta.bench.plan_run import run_seed

    deadline = time.monotonic() + wait_s
    replicas = discover(session)
    while not replicas and time.monotonic() < deadline:
        time.sleep(0.5)
        replicas = discover(session)
    needed = {m.split(":")[0] for m, _, _ in todo}
    able = [r for r in replicas if needed <= set(r.methods)]
    for r in replicas:
        if r not in able:
            log(f"replica {r.id} lacks {', '.join(sorted(needed - set(r.methods)))}: not used")
    if not able:
        raise RuntimeError(
            f"--planners zenoh: no replica serves all of {', '.join(sorted(needed))}"
            if replicas
            else f"--planners zenoh: no replica answers {KEY_PREFIX}/*"
        )
    replicas = able
    slots = sum(r.slots for r in replicas)
    log(
        f"{len(replicas)} replicas, {slots} slots: "
        + ", ".join(f"{r.id} ({r.slots})" for r in replicas)
    )
    work: queue.Queue = queue.Queue()
    for item in todo:
        work.put(item)
    written = [0]
    lock = threading.Lock()
    started = time.perf_counter()

    def worker(replica: ReplicaInfo) -> None:
        while True:
            try:
                method, q, path = work.get_nowait()
            except queue.Empty:
                return
            request = {"method": method, "query": q.to_dict(), "seed": run_seed(seed, q.id)}
            record, error = None, "no reply"
            for reply in session.get(
                f"{KEY_PREFIX}/{replica.id}", payload=json.dumps(request), timeout=RUN_TIMEOUT_S
            ):
                if reply.ok is not None:
                    record = json.loads(reply.ok.payload.to_bytes())
                else:
                    error = reply.err.payload.to_bytes().decode(errors="replace")
            with lock:
                if record is None:
                    log(f"[remote] {method} {q.id} on {replica.id} failed: {error} (left to rerun)")
                    continue
                tmp = Path(path).with_suffix(".tmp")
                tmp.write_text(json.dumps(record, indent=1))
                tmp.replace(path)
                written[0] += 1
                k = written[0]
                mark = (
                    "ok "
                    if record["task_success"]
                    else ("geo" if record["geometric_success"] else "x  ")
                )
                eta = (time.perf_counter() - started) / k * max(0, len(todo) - k)
                log(
                    f"[{k:>4}/{len(todo)}] {mark} {method:<12} {q.id:<14} "
                    f"{_fmt(record.get('time'))} s  {record.get('reason') or ''}  "
                    f"({replica.id}, eta {eta:.0f} s)"
                )

    threads = [
        threading.Thread(target=worker, args=(r,), daemon=True)
        for r in replicas
        for _ in range(r.slots)
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return written[0]


def serve(argv=None) -> int:
    """``python -m manta.bench.remote serve``: one replica until SIGINT/SIGTERM."""
    import argparse
    import signal

    parser = argparse.ArgumentParser(prog="python -m manta.bench.remote", description=__doc__)
    parser.add_argument("command", choices=["serve"])
    parser.add_argument("--jobs", type=int, default=max(1, os.cpu_count() or 1))
    parser.add_argument("--listen", action="append", default=[], help="zenoh endpoint")
    parser.add_argument("--connect", action="append", default=[], help="zenoh endpoint")
    parser.add_argument("--id", default=None, help="replica id (default: host-pid-random)")
    args = parser.parse_args(argv)
    try:
        config = zenoh_config(args.listen, args.connect)
        if args.jobs < 1:
            raise ValueError(f"--jobs: must be >= 1, got {args.jobs}")
    except ValueError as error:
        print(f"manta bench remote: {error}", file=sys.stderr)
        return 2
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    with zenoh.open(config) as session:
        replica = Replica(session, args.jobs, args.id)
        print(f"replica {replica.id}: {replica.jobs} slots, methods {replica.methods}", flush=True)
        try:
            stop.wait()
        finally:
            replica.close()
    return 0


if __name__ == "__main__":
    sys.exit(serve())

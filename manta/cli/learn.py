"""``manta learn``: MC-PILCO learning trials, in process or live.

Trial 0 runs the paper's PD baseline, then each trial fits the GP model,
optimises the policy and runs it; every trial's data, metrics and policy file
land under ``--out/trial_<k>/``.

In process (default) the trials drive ``sim_bridge.simulator.Simulator``
directly. With ``--live`` the same :class:`manta.control.learner.Learner`
runs in a learner service (``services.learner.LiveTraining``) and drives the
controller over Zenoh and MAVLink (``services.live_vehicle.LiveVehicle``);
each new policy is published on ``learner/policy`` and the controller
hot-swaps to it. ``--live`` joins a running stack (``manta up --profile sim``,
through ``--connect``, the supervisor's hub by default); ``--live
--start-sim`` starts what it needs itself: a hub, the simulator with its
Zenoh side channel (``sim/reset``) and a controller.
"""

from __future__ import annotations

import contextlib
import socket
import subprocess
import sys
import time


def register(subparsers) -> None:
    parser = subparsers.add_parser("learn", help="learn an MC-PILCO tracking policy in simulation")
    parser.add_argument("--profile", default="cpu", help="paper, cpu or tiny (default cpu)")
    parser.add_argument("--out", default="results/learn", help="folder for trial files")
    parser.add_argument(
        "--reference",
        default="training",
        help="'training' or FAMILY:SEED (s_curve, gentle_tube, vertical_tube, helix)",
    )
    parser.add_argument("--duration", type=float, default=30.0, help="reference length [s]")
    parser.add_argument("--seed", type=int, default=0, help="learning seed")
    parser.add_argument("--device", default="auto", help="auto, cpu or cuda")
    parser.add_argument(
        "--live", action="store_true", help="through the controller over Zenoh/MAVLink"
    )
    parser.add_argument(
        "--connect",
        default="tcp/127.0.0.1:7447",
        metavar="ENDPOINT",
        help="--live: the stack's Zenoh hub (default: manta up's supervisor)",
    )
    parser.add_argument("--vehicle", default="sim", help="--live: keys are manta/<vehicle>/...")
    parser.add_argument(
        "--start-sim",
        action="store_true",
        help="--live: start a hub, the simulator (with sim/reset) and a controller first",
    )
    parser.add_argument(
        "--reset",
        default="auto",
        choices=("auto", "sim", "fly"),
        help="--live: reset through sim/reset, or fly there with PD (auto: sim if it answers)",
    )
    parser.set_defaults(func=run)


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _wait_for_tcp(port: int, process: subprocess.Popen, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"the simulator exited ({process.returncode}) before serving")
        with contextlib.suppress(OSError), socket.create_connection(("127.0.0.1", port), 0.2):
            return
        time.sleep(0.1)
    raise RuntimeError(f"the simulator did not serve tcp:127.0.0.1:{port} within {timeout_s} s")


@contextlib.contextmanager
def sim_stack(vehicle: str = "sim", controller_args=(), log_dir=None):
    """A hub, the simulator (MAVLink on a free TCP port, Zenoh side channel) and a controller.

    Yields the hub endpoint to connect to. The controller sets STABILIZE and
    arms, as in ``deploy/profiles/sim.toml``; ``controller_args`` adds flags
    (``--policy FILE``). Processes write to ``log_dir`` (sim.log, controller.log)
    or are silent; all are stopped (SIGTERM, then SIGKILL) on exit.
    """
    import zenoh

    from services.session import ZenohProfile

    hub_endpoint = f"tcp/127.0.0.1:{_free_port()}"
    mavlink_port = _free_port()
    hub = zenoh.open(ZenohProfile.hub(hub_endpoint).to_config())
    processes: list[subprocess.Popen] = []
    logs = []

    def start(name, command):
        if log_dir is None:
            out = subprocess.DEVNULL
        else:
            out = open(f"{log_dir}/{name}.log", "wb")  # noqa: SIM115 - closed below
            logs.append(out)
        processes.append(subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT))
        return processes[-1]

    try:
        sim = start(
            "sim",
            [sys.executable, "-m", "sim_bridge", "--tcp", f"127.0.0.1:{mavlink_port}",
             "--udp-client", "", "--reach-udp", "", "--zenoh", "--vehicle", vehicle,
             "--zenoh-connect", hub_endpoint],
        )  # fmt: skip
        _wait_for_tcp(mavlink_port, sim, 60.0)
        start(
            "controller",
            [sys.executable, "-m", "services.controller", "--vehicle", vehicle,
             "--zenoh-connect", hub_endpoint, "--mavlink", f"tcp:127.0.0.1:{mavlink_port}",
             "--arm", "STABILIZE", *controller_args],
        )  # fmt: skip
        yield hub_endpoint
    finally:
        for process in reversed(processes):
            if process.poll() is None:
                process.terminate()
        for process in reversed(processes):
            try:
                process.wait(timeout=10.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        for out in logs:
            out.close()
        hub.close()


def run_live(args, reference, progress):
    """The trials through a learner service against a live controller; the LearningResult."""
    from manta.keys import Keys
    from services.learner import LiveTraining
    from services.live_vehicle import LiveVehicleConfig
    from services.session import Service, ZenohProfile

    with contextlib.ExitStack() as stack:
        endpoint = args.connect
        if args.start_sim:
            endpoint = stack.enter_context(sim_stack(args.vehicle))
            progress(f"started a simulator and a controller (hub {endpoint})")
        service = stack.enter_context(
            Service("learner", ZenohProfile(connect=(endpoint,)), Keys(args.vehicle))
        )
        training = LiveTraining(
            service,
            reference,
            args.profile,
            out_dir=args.out,
            seed=args.seed,
            device=args.device,
            vehicle=LiveVehicleConfig(reset=args.reset),
            progress=progress,
        )
        training.vehicle.wait_for_state(0, timeout_s=60.0)
        progress(f"controller's vehicle/state is live on manta/{args.vehicle}")
        training.start()
        while not training.done.wait(0.5):
            service.beat()
            training.step()
        if training.error is not None:
            raise training.error
        training.republish()
        return training.result


def run(args) -> int:
    import json
    from pathlib import Path

    from manta.control.learner import Learner
    from manta.control.references import reference_named

    reference = reference_named(args.reference, args.duration)

    def progress(message):
        print(message, flush=True)

    if args.live:
        result = run_live(args, reference, progress)
    else:
        from manta.control.vehicle import PilotInputVehicle
        from sim_bridge.simulator import Simulator

        vehicle = PilotInputVehicle(Simulator(), mode="STABILIZE")
        learner = Learner(
            vehicle,
            reference,
            args.profile,
            out_dir=args.out,
            seed=args.seed,
            device=args.device,
            progress=progress,
        )
        result = learner.run()
    rows = result.summary()
    print(
        f"{'trial':>5} {'ctrl':>6} {'RMSE_p':>8} {'RMSE_psi':>8} {'max e_p':>8} {'GP s':>6} "
        f"{'opt s':>6}"
    )
    for row in rows:
        print(
            f"{row['trial']:>5} {row['controller']:>6} {row['rmse_p']:8.3f} "
            f"{row['rmse_psi']:8.3f} {row['max_ep']:8.3f} {row.get('gp_fit_s', 0):6.1f} "
            f"{row.get('optimise_s', 0):6.1f}"
        )
    out = Path(args.out)
    (out / "summary.json").write_text(
        json.dumps(
            {"profile": result.profile.name, "device": result.device, "trials": rows}, indent=2
        )
    )
    final = rows[-1]["trial"]
    print(f"final policy: {out / f'trial_{final}' / 'policy.bin'}")
    return 0

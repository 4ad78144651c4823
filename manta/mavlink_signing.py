"""MAVLink2 message signing as ArduSub does it, for the sim bridge and its clients.

One module for both sides of the link (the simulator's endpoint, the controller and
``manta send``): wire-level code over pymavlink, below every layer that uses it.

The vehicle side (:class:`VehicleSigning`) follows ArduPilot's
``libraries/GCS_MAVLink/GCS_Signing.cpp`` and the C library's
``mavlink_signature_check`` (``mavlink_helpers.h``):

- SETUP_SIGNING (256) sets one 32-byte key and a timestamp for **every** link.
  It is refused while armed (STATUSTEXT "ERROR: Won't setup signing when
  armed"). An all-zero key with timestamp 0 turns signing off. Nothing is sent
  back on success. Once a key is set, an unsigned or badly signed
  SETUP_SIGNING is dropped like any other frame, so a key can only be changed
  from a signed link (or, before any key exists, from any link).
- Loading a key starts each link's timestamp one minute past the stored one
  (``load_signing_key``: ``key.timestamp + 60 s``), in 10 us units since
  2015-01-01 (:func:`timestamp_now`).
- With a key set, every frame sent is signed, and a received frame is executed
  only when its signature is right and its timestamp is newer than the last one
  seen on its stream (link id, sysid, compid); the streams table is shared by
  all links (so a frame replayed on another link is refused too) and holds at
  most 16 streams. A new stream's timestamp may lag ours by at most one
  minute. The signature is checked before the timestamp is recorded (pymavlink's
  own check records it first, so a forged frame could push a stream's clock
  ahead; this module replaces that check on the connections it configures).
- ``accept_unsigned_callback`` lets unsigned (or badly signed) RADIO_STATUS and
  RADIO frames through on any link (radio modems inject them), and everything
  on ``MAVLINK_COMM_0``, which ArduPilot assumes is USB. Our links are network
  sockets, so no link is trusted by default; ``accept_unsigned_link_ids={0}``
  reproduces ArduPilot's channel-0 exemption exactly (the first link to
  connect is link 0).

Known difference: ArduPilot parses byte by byte, so a frame right behind a
SETUP_SIGNING in the same read already meets the new key; pymavlink decodes a
read at once, so such a frame is judged by the settings before it.

The client side (:func:`load_key_file`, :func:`enable_client_signing`) is what
the controller and ``manta send`` use with ``--mavlink-key FILE``, and
``python -m manta.mavlink_signing setup`` provisions a vehicle (as MAVProxy's
``signing setup`` does).

Key file format (``--mavlink-key FILE``), in this order:

1. exactly 32 bytes: the raw key;
2. 64 hexadecimal digits (surrounding whitespace ignored): the key in hex;
3. anything else: a pass phrase (one line, surrounding whitespace stripped),
   hashed with SHA-256 into the key, as MAVProxy's ``signing setup PASSPHRASE``
   does, so the same phrase works in MAVProxy.

A key file must not be readable by group or others (``chmod 600 FILE``).
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import hmac
import logging
import os
import stat
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable
from pathlib import Path

from pymavlink.dialects.v20 import ardupilotmega as mavlink

KEY_LENGTH = 32
MAVLINK_EPOCH_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC
TIMESTAMP_UNITS_PER_S = 100_000  # 10 us
NEW_STREAM_WINDOW = 6000 * 1000  # a new stream may lag by one minute (mavlink_helpers.h)
LOAD_TIMESTAMP_ADVANCE = 60 * 100 * 1000  # load_signing_key(): stored timestamp + 60 s
MAX_SIGNING_STREAMS = 16  # MAVLINK_MAX_SIGNING_STREAMS
ACCEPT_UNSIGNED_MESSAGE_IDS = frozenset(
    {mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_RADIO}
)
ARMED_REFUSAL = "ERROR: Won't setup signing when armed"

# Why a frame was refused (the C library's MAVLINK_SIGNING_STATUS_*), for counters.
OK = "ok"
BAD_SIGNATURE = "bad_signature"
REPLAY = "replay"
OLD_TIMESTAMP = "old_timestamp"
TOO_MANY_STREAMS = "too_many_streams"
UNSIGNED = "unsigned"

log = logging.getLogger(__name__)


def timestamp_now(unix_s: float | None = None) -> int:
    """MAVLink signing time: 10 us units since 2015-01-01 UTC (0 before it)."""
    now = time.time() if unix_s is None else unix_s
    return max(0, int((now - MAVLINK_EPOCH_UNIX_S) * TIMESTAMP_UNITS_PER_S))


def key_from_passphrase(passphrase: str) -> bytes:
    """MAVProxy's ``signing setup PASSPHRASE``: the key is SHA-256 of the phrase."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def parse_key(data: bytes) -> bytes:
    """A key file's content -> the 32-byte key (raw, hex, or hashed pass phrase)."""
    if len(data) == KEY_LENGTH:
        return bytes(data)
    try:
        text = data.decode("utf-8").strip()
    except UnicodeDecodeError as exc:
        raise ValueError(
            f"a MAVLink key file must hold 32 raw bytes, 64 hex digits or a UTF-8 pass phrase; "
            f"got {len(data)} bytes that are none of these"
        ) from exc
    if not text:
        raise ValueError(
            "the MAVLink key file is empty; allowed: 32 raw bytes, 64 hex digits or a pass phrase"
        )
    if "\n" in text:
        raise ValueError("a MAVLink key pass phrase must be one line; the file has several")
    if len(text) == 2 * KEY_LENGTH and all(c in "0123456789abcdefABCDEF" for c in text):
        return bytes.fromhex(text)
    return key_from_passphrase(text)


def load_key_file(path: str | os.PathLike) -> bytes:
    """Read a key file (see the module docstring); refuses one others can read."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except OSError as exc:
        raise ValueError(f"MAVLink key file {path}: {exc.strerror}") from exc
    if not stat.S_ISREG(mode):
        raise ValueError(f"MAVLink key file {path} is not a regular file")
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ValueError(
            f"MAVLink key file {path} is accessible by group or others "
            f"(mode {stat.S_IMODE(mode):04o}); allowed: owner only (chmod 600 {path})"
        )
    return parse_key(path.read_bytes())


def _check_signature(
    signing,
    streams: dict,
    status: Counter,
    msgbuf: bytearray,
    src_system: int,
    src_component: int,
) -> bool:
    """``mavlink_signature_check``: signature first, then the stream's timestamp."""
    link_id = msgbuf[-13]
    timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
    digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
    if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
        status[BAD_SIGNATURE] += 1
        return False
    stream = (link_id, src_system, src_component)
    last = streams.get(stream)
    if last is None:
        if len(streams) >= MAX_SIGNING_STREAMS:
            status[TOO_MANY_STREAMS] += 1
            return False
        if timestamp + NEW_STREAM_WINDOW < signing.timestamp:
            status[OLD_TIMESTAMP] += 1
            return False
    elif timestamp <= last:
        status[REPLAY] += 1
        return False
    streams[stream] = timestamp
    signing.timestamp = max(signing.timestamp, timestamp)
    status[OK] += 1
    return True


class VehicleSigning:
    """The autopilot's signing state: one key for all links, one streams table.

    ``attach(mav, link)`` makes a link's pymavlink parser/encoder follow the
    current key (idempotent; the endpoint calls it whenever it touches a link),
    ``setup(...)`` is the SETUP_SIGNING handler. ``rejected`` counts refused
    frames by reason (``unsigned``, ``bad_signature``, ``replay``,
    ``old_timestamp``, ``too_many_streams``); ``accepted`` counts good
    signatures and the unsigned frames let through.
    """

    def __init__(
        self,
        key: bytes | None = None,
        initial_timestamp: int = 0,
        accept_unsigned_link_ids: Iterable[int] = (),
    ):
        self.accept_unsigned_link_ids = frozenset(int(i) for i in accept_unsigned_link_ids)
        self.key: bytes | None = None
        self.stored_timestamp = 0
        self.streams: dict[tuple[int, int, int], int] = {}
        self.generation = 0
        self.rejected: Counter = Counter()
        self.accepted: Counter = Counter()
        self._link_ids: dict[object, int] = {}
        self._per_link: dict[int, mavlink.MAVLinkSigning] = {}
        if key is not None:
            self.load(key, initial_timestamp)

    @property
    def active(self) -> bool:
        return self.key is not None

    def load(self, key: bytes, timestamp: int) -> None:
        """Store a key and activate it on every link (all zero + timestamp 0: off)."""
        key = bytes(key)
        if len(key) != KEY_LENGTH:
            raise ValueError(f"a MAVLink signing key must be {KEY_LENGTH} bytes, got {len(key)}")
        if not 0 <= int(timestamp) < 2**64:
            raise ValueError(f"signing timestamp must be in [0, 2**64), got {timestamp}")
        self.generation += 1
        self._per_link.clear()
        self.streams.clear()
        if timestamp == 0 and not any(key):
            self.key = None
            self.stored_timestamp = 0
            return
        self.key = key
        self.stored_timestamp = int(timestamp)

    def setup(self, secret_key: Iterable[int] | bytes, initial_timestamp: int, armed: bool):
        """Handle SETUP_SIGNING; returns the STATUSTEXT to send when refused, else None."""
        if armed:
            return ARMED_REFUSAL
        key = bytes(secret_key)
        if len(key) != KEY_LENGTH:
            return f"ERROR: signing key must be {KEY_LENGTH} bytes, got {len(key)}"
        self.load(key, int(initial_timestamp))
        return None

    def link_id(self, link) -> int:
        """The link's id (ArduPilot: its channel number), in order of first sight."""
        if link not in self._link_ids:
            self._link_ids[link] = min(len(self._link_ids), 255)
        return self._link_ids[link]

    def forget(self, link) -> None:
        self._link_ids.pop(link, None)

    def _accept_unsigned(self, link_id: int, mav, msg_id: int) -> bool:
        # A signed frame that failed the check was counted there; an unsigned one is counted here.
        was_signed = getattr(mav, "_manta_checked_signed", False)
        mav._manta_checked_signed = False
        if link_id in self.accept_unsigned_link_ids or msg_id in ACCEPT_UNSIGNED_MESSAGE_IDS:
            self.accepted[UNSIGNED] += 1
            return True
        if not was_signed:
            self.rejected[UNSIGNED] += 1
        return False

    def _check(self, mav, msgbuf, src_system, src_component) -> bool:
        mav._manta_checked_signed = True
        status: Counter = Counter()
        ok = _check_signature(mav.signing, self.streams, status, msgbuf, src_system, src_component)
        if ok:
            self.accepted[OK] += 1
            mav._manta_checked_signed = False
        else:
            self.rejected.update(status)
        return ok

    def attach(self, mav, link) -> None:
        """Make ``mav`` (one link's parser/encoder) sign and check with the current key."""
        if getattr(mav, "_manta_signing", None) == (id(self), self.generation):
            return
        mav._manta_signing = (id(self), self.generation)
        mav._manta_checked_signed = False
        if self.key is None:
            mav.signing = mavlink.MAVLinkSigning()
            mav.__dict__.pop("check_signature", None)
            return
        link_id = self.link_id(link)
        signing = self._per_link.get(link_id)
        if signing is None:
            signing = mavlink.MAVLinkSigning()
            signing.secret_key = self.key
            signing.link_id = link_id
            signing.timestamp = self.stored_timestamp + LOAD_TIMESTAMP_ADVANCE
            signing.sign_outgoing = True
            signing.stream_timestamps = self.streams
            self._per_link[link_id] = signing
        signing.allow_unsigned_callback = functools.partial(self._unsigned_hook, link_id)
        mav.signing = signing
        mav.check_signature = functools.partial(self._check, mav)

    def _unsigned_hook(self, link_id: int, mav, msg_id: int) -> bool:
        return self._accept_unsigned(link_id, mav, msg_id)


class WallClockSigning(mavlink.MAVLinkSigning):
    """pymavlink's signing state with a timestamp that never falls behind the wall clock.

    pymavlink adds 1 (10 us) per signed frame; two programs sharing a stream
    (same sysid, compid and link id) would then lock each other out: the one that
    started later is ahead by the time between their starts. The MAVLink spec asks
    for a timestamp that follows real time, which this gives (still strictly
    increasing).
    """

    def __init__(self) -> None:
        super().__init__()
        self._timestamp = 0

    @property
    def timestamp(self) -> int:
        return max(self._timestamp, timestamp_now())

    @timestamp.setter
    def timestamp(self, value: int) -> None:
        self._timestamp = int(value)


_next_link_id = [int.from_bytes(os.urandom(1), "little") % 255 + 1]


def _client_link_id() -> int:
    """1..255: random per process, then the next one per connection (0 is the vehicle's)."""
    link_id = _next_link_id[0]
    _next_link_id[0] = link_id % 255 + 1
    return link_id


def enable_client_signing(
    link,
    key: bytes,
    link_id: int | None = None,
    logger: Callable[[str], None] | None = None,
) -> None:
    """Sign what a pymavlink connection sends and accept only signed frames back.

    ``link``: a ``mavutil`` connection. Unsigned frames from the vehicle are
    refused (RADIO_STATUS / RADIO excepted, as on the vehicle); the first
    refused unsigned HEARTBEAT is reported through ``logger`` (default: this
    module's logger), since it means the vehicle has no key or is not ours.
    The timestamp follows the wall clock (:class:`WallClockSigning`); the link
    id is distinct for each connection of a process (random across processes),
    so the controller and ``manta send`` on one sysid do not share a stream.
    """
    if len(key) != KEY_LENGTH:
        raise ValueError(f"a MAVLink signing key must be {KEY_LENGTH} bytes, got {len(key)}")
    report = logger or log.warning
    warned = []

    def allow_unsigned(mav, msg_id: int) -> bool:
        if msg_id in ACCEPT_UNSIGNED_MESSAGE_IDS:
            return True
        if msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT and not warned:
            warned.append(True)
            report(
                "MAVLink signing: refused a HEARTBEAT that is unsigned or signed with another "
                "key; the vehicle must hold the same key (python -m manta.mavlink_signing setup)"
            )
        return False

    signing = WallClockSigning()
    signing.secret_key = bytes(key)
    signing.sign_outgoing = True
    signing.allow_unsigned_callback = allow_unsigned
    signing.link_id = _client_link_id() if link_id is None else int(link_id)
    signing.timestamp = timestamp_now()
    link.mav.signing = signing
    streams: dict = {}
    status: Counter = Counter()
    mav = link.mav
    mav.check_signature = lambda msgbuf, sysid, compid: _check_signature(
        mav.signing, streams, status, msgbuf, sysid, compid
    )
    link.signing_status = status


def send_setup_signing(link, key: bytes, target_system: int, initial_timestamp: int | None = None):
    """Send SETUP_SIGNING (the new key) to the vehicle; all zero bytes turn signing off."""
    if len(key) != KEY_LENGTH:
        raise ValueError(f"a MAVLink signing key must be {KEY_LENGTH} bytes, got {len(key)}")
    stamp = timestamp_now() if initial_timestamp is None else int(initial_timestamp)
    if not any(key):
        stamp = 0
    link.mav.setup_signing_send(target_system, 1, list(bytes(key)), stamp)


def _setup_command(args) -> int:
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    new_key = bytes(KEY_LENGTH) if args.disable else load_key_file(args.key)
    link = mavutil.mavlink_connection(args.mavlink, source_system=args.source_system)
    try:
        if args.current_key:
            enable_client_signing(link, load_key_file(args.current_key))
        heartbeat = link.wait_heartbeat(timeout=args.timeout)
        if heartbeat is None:
            print(f"signing: no heartbeat on {args.mavlink} within {args.timeout:g} s")
            return 1
        target = link.target_system or heartbeat.get_srcSystem()
        send_setup_signing(link, new_key, target)
        if args.disable:
            print(f"SETUP_SIGNING (off) sent to system {target}")
            return 0
        link.disable_signing()
        enable_client_signing(link, new_key)
        deadline = time.monotonic() + args.timeout
        while time.monotonic() < deadline:
            link.mav.heartbeat_send(
                mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
            msg = link.recv_match(type=["HEARTBEAT", "STATUSTEXT"], blocking=True, timeout=0.5)
            if msg is None:
                continue
            if msg.get_type() == "STATUSTEXT" and "signing" in msg.text:
                print(f"signing: the vehicle refused: {msg.text}")
                return 1
            if msg.get_type() == "HEARTBEAT" and getattr(msg, "_signed", False):
                print(f"system {target} signs with the new key")
                return 0
        print(f"signing: no signed heartbeat within {args.timeout:g} s (refused or not ArduPilot)")
        return 1
    finally:
        link.close()


def main(argv: list[str] | None = None) -> int:
    """``python -m manta.mavlink_signing``: provision a vehicle's key, or make a key file."""
    parser = argparse.ArgumentParser(prog="python -m manta.mavlink_signing", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    setup = sub.add_parser("setup", help="send SETUP_SIGNING to a vehicle (disarmed)")
    setup.add_argument("--mavlink", required=True, metavar="CONN", help="pymavlink connection")
    group = setup.add_mutually_exclusive_group(required=True)
    group.add_argument("--key", metavar="FILE", help="the new key file")
    group.add_argument("--disable", action="store_true", help="turn signing off (zero key)")
    setup.add_argument(
        "--current-key", metavar="FILE", help="sign the request with the key the vehicle holds"
    )
    setup.add_argument("--source-system", type=int, default=255)
    setup.add_argument("--timeout", type=float, default=10.0)
    keygen = sub.add_parser("keygen", help="write a new random 32-byte key file (mode 600)")
    keygen.add_argument("path")
    args = parser.parse_args(argv)
    try:
        if args.command == "keygen":
            fd = os.open(args.path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
            with os.fdopen(fd, "wb") as f:
                f.write(os.urandom(KEY_LENGTH))
            print(f"wrote a 32-byte key to {args.path}")
            return 0
        return _setup_command(args)
    except (ValueError, FileExistsError) as exc:
        print(f"signing: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())

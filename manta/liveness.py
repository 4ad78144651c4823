"""What a process shows the supervisor to say it is alive and that it is itself: the
heartbeat's period, its per-child key and its signature (issue 17: a heartbeat that only
its own process can produce). Wire-level and pure, shared by the services
(``services.session``, ``services.supervisor``) and the simulator's side channel.

A heartbeat's Zenoh attachment is the publisher's 8-byte sequence number followed by
HMAC-SHA256(key, payload) truncated to ``MAC_SIZE`` bytes; the key is fresh for each
child start and travels in ``MANTA_HEARTBEAT_KEY``, which the child removes from its
environment at start so that its own children do not inherit it.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import struct

from manta import msgs

HEARTBEAT_PERIOD_S = 0.2
HEARTBEAT_KEY_ENV = "MANTA_HEARTBEAT_KEY"
RESTARTS_ENV = "MANTA_RESTARTS"  # how often the supervisor restarted this child (0: first)
MAC_SIZE = 16
SEQUENCE = struct.Struct("<Q")


def restarts() -> int:
    """How often the supervisor has restarted this process (0 when run by hand)."""
    try:
        return max(0, int(os.environ.get(RESTARTS_ENV, "0")))
    except ValueError:
        return 0


def heartbeat_mac(key: bytes, payload: bytes) -> bytes:
    """The signature a heartbeat carries: HMAC-SHA256 of its payload, truncated to 16 bytes."""
    return hmac.new(key, payload, hashlib.sha256).digest()[:MAC_SIZE]


def heartbeat_attachment(sequence: int, key: bytes | None, payload: bytes) -> bytes:
    """The attachment of a published sample: its sequence, and with a key its signature."""
    attachment = SEQUENCE.pack(sequence)
    return attachment + heartbeat_mac(key, payload) if key is not None else attachment


def new_heartbeat_key() -> str:
    """A fresh key for one child's life (hex, as it travels in ``MANTA_HEARTBEAT_KEY``)."""
    return os.urandom(16).hex()


def take_heartbeat_key() -> bytes | None:
    """This process's heartbeat key, removed from the environment so its children do not
    inherit it (None when no supervisor started it)."""
    text = os.environ.pop(HEARTBEAT_KEY_ENV, "")
    try:
        return bytes.fromhex(text) if text else None
    except ValueError:
        return None


def verify_heartbeat(sample, key: bytes) -> msgs.Heartbeat:
    """The heartbeat of a sample signed with ``key``; ValueError saying why it does not count."""
    attachment = sample.attachment
    raw = attachment.to_bytes() if attachment is not None else b""
    if len(raw) != SEQUENCE.size + MAC_SIZE:
        raise ValueError("heartbeat is not signed")
    payload = sample.payload.to_bytes()
    if not hmac.compare_digest(raw[SEQUENCE.size :], heartbeat_mac(key, payload)):
        raise ValueError("heartbeat signature does not match the child's key")
    return msgs.decode(payload, str(sample.encoding), expected=msgs.Heartbeat)

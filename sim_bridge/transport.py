"""MAVLink byte transports as ArduSub offers them.

- :class:`TcpServer`: SITL's SERIAL0 (``tcp:5760``); each accepted client is a link.
- :class:`UdpServer`: listens and replies to the last peer it heard from, as
  ArduPilot's UDP server port (and a router's "UDP server" endpoint) does; a
  client dialling ``udpout:host:port`` reaches it.
- :class:`UdpClient`: pushes to a fixed GCS address, as BlueOS's "GCS Client
  Link" (``udpout 192.168.2.1:14550``) does; a GCS on ``udpin:0.0.0.0:14550``
  hears it, and its replies come back on the same socket.

Everything is non-blocking: :meth:`poll` returns what arrived, :meth:`Link.send`
never blocks (a full socket buffer drops the datagram or closes the TCP link,
as a saturated serial port would lose bytes).
"""

from __future__ import annotations

import errno
import selectors
import socket
from dataclasses import dataclass, field

MAX_DATAGRAM = 65535


@dataclass(eq=False)
class Link:
    """One MAVLink peer."""

    name: str
    _sock: socket.socket | None = None
    _address: tuple | None = None
    closed: bool = False
    bytes_sent: int = 0
    bytes_received: int = 0
    _udp: bool = field(default=False, repr=False)

    def send(self, data: bytes) -> None:
        if self.closed or self._sock is None or not data:
            return
        try:
            if self._udp:
                if self._address is None:
                    return
                self._sock.sendto(data, self._address)
            else:
                self._sock.sendall(data)
            self.bytes_sent += len(data)
        except BlockingIOError:
            if not self._udp:
                self.close()
        except OSError as exc:
            # A UDP peer that went away reports ECONNREFUSED on the next send: keep listening.
            if not self._udp or exc.errno not in (errno.ECONNREFUSED, errno.ENETUNREACH):
                if not self._udp:
                    self.close()

    def close(self) -> None:
        if not self.closed and not self._udp and self._sock is not None:
            try:
                self._sock.close()
            except OSError:
                pass
        self.closed = True


def _check_port(port: int, name: str) -> int:
    if not 0 <= int(port) <= 65535:
        raise ValueError(f"{name} must be in [0, 65535], got {port}")
    return int(port)


class Transport:
    """Base: a set of sockets registered in a selector."""

    def __init__(self):
        self.selector = selectors.DefaultSelector()

    @property
    def links(self) -> list[Link]:
        raise NotImplementedError

    @property
    def description(self) -> str:
        raise NotImplementedError

    def poll(self, timeout: float = 0.0) -> list[tuple[Link, bytes]]:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError


class TcpServer(Transport):
    """A TCP server accepting any number of MAVLink clients."""

    def __init__(self, host: str = "127.0.0.1", port: int = 5760):
        super().__init__()
        self.host = host
        self._server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._server.bind((host, _check_port(port, "tcp port")))
        self._server.listen(8)
        self._server.setblocking(False)
        self.port = self._server.getsockname()[1]
        self.selector.register(self._server, selectors.EVENT_READ, None)
        self._links: list[Link] = []

    @property
    def links(self) -> list[Link]:
        return [link for link in self._links if not link.closed]

    @property
    def description(self) -> str:
        return f"tcp:{self.host}:{self.port}"

    def poll(self, timeout: float = 0.0) -> list[tuple[Link, bytes]]:
        received = []
        # A link a failed send closed still holds its fd's selector entry: drop it before
        # accepting, or a new client given the same fd number cannot be registered.
        for link in [link for link in self._links if link.closed]:
            self._drop(link)
        for key, _ in self.selector.select(timeout):
            if key.data is None:
                try:
                    client, address = self._server.accept()
                except BlockingIOError:
                    continue
                client.setblocking(False)
                client.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                link = Link(name=f"tcp:{address[0]}:{address[1]}", _sock=client)
                self._links.append(link)
                self.selector.register(client, selectors.EVENT_READ, link)
                continue
            link: Link = key.data
            try:
                data = link._sock.recv(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if not data:
                self._drop(link)
                continue
            link.bytes_received += len(data)
            received.append((link, data))
        for link in [link for link in self._links if link.closed]:
            self._drop(link)
        return received

    def _drop(self, link: Link) -> None:
        try:
            self.selector.unregister(link._sock)
        except (KeyError, ValueError, OSError):
            pass
        link.close()
        if link in self._links:
            self._links.remove(link)

    def close(self) -> None:
        for link in list(self._links):
            self._drop(link)
        self.selector.close()
        self._server.close()


class _UdpTransport(Transport):
    def __init__(self, bind_host: str, bind_port: int, link_name: str, address=None):
        super().__init__()
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((bind_host, bind_port))
        self._sock.setblocking(False)
        self.host = bind_host
        self.port = self._sock.getsockname()[1]
        self.link = Link(name=link_name, _sock=self._sock, _address=address, _udp=True)
        self.selector.register(self._sock, selectors.EVENT_READ, self.link)

    @property
    def links(self) -> list[Link]:
        return [self.link]

    def poll(self, timeout: float = 0.0) -> list[tuple[Link, bytes]]:
        received = []
        if not self.selector.select(timeout):
            return received
        while True:
            try:
                data, address = self._sock.recvfrom(MAX_DATAGRAM)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                # ICMP port-unreachable from a vanished peer surfaces here on Linux.
                continue
            self._learn(address)
            self.link.bytes_received += len(data)
            received.append((self.link, data))
        return received

    def _learn(self, address) -> None:
        pass

    def close(self) -> None:
        self.selector.close()
        self._sock.close()
        self.link.closed = True


class UdpServer(_UdpTransport):
    """Listens on ``host:port`` and answers the most recent sender."""

    def __init__(self, host: str = "0.0.0.0", port: int = 14550):
        super().__init__(host, _check_port(port, "udp server port"), f"udpin:{host}:{port}")

    @property
    def description(self) -> str:
        return f"udpin:{self.host}:{self.port} (dial it with udpout:HOST:{self.port})"

    def _learn(self, address) -> None:
        self.link._address = address


class UdpClient(_UdpTransport):
    """Pushes to a GCS at ``host:port`` from an ephemeral local port."""

    def __init__(self, host: str = "127.0.0.1", port: int = 14550):
        target = (host, _check_port(port, "udp client port"))
        super().__init__("0.0.0.0", 0, f"udpout:{host}:{port}", address=target)
        self.target = target

    @property
    def description(self) -> str:
        host, port = self.target
        return f"udpout:{host}:{port} (listen with udpin:0.0.0.0:{port})"


def parse_endpoint(spec: str) -> Transport:
    """``tcp:HOST:PORT`` | ``udpin:HOST:PORT`` (server) | ``udpout:HOST:PORT`` (push)."""
    parts = spec.split(":")
    if len(parts) != 3 or parts[0] not in ("tcp", "udpin", "udpout"):
        raise ValueError(
            f"endpoint must be tcp:HOST:PORT, udpin:HOST:PORT or udpout:HOST:PORT, got {spec!r}"
        )
    kind, host, port_text = parts
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(
            f"endpoint port must be an integer in [0, 65535], got {port_text!r}"
        ) from None
    if kind == "tcp":
        return TcpServer(host, port)
    if kind == "udpin":
        return UdpServer(host, port)
    return UdpClient(host, port)

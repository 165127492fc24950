"""UDP datagrams between the robot and in-process hosts (lwIP's sockets, as the firmware uses).

Robot side: ``udp_bind(port)`` gives a socket whose ``recvfrom`` blocks the calling task on the
socket's receive queue (lwIP's mailbox, 6 datagrams as ESP-IDF's default
``CONFIG_LWIP_UDP_RECVMBOX_SIZE``; a full mailbox drops the datagram) and ``sendto`` hands a
datagram to the network at once. Host side: ``udp.host_send(port, data, src)`` delivers a
datagram to the robot's port at a virtual time; ``udp.outbox`` holds every datagram the robot
sent, with its time and destination, and ``listeners`` see each as it goes out. Datagrams to a
port nobody bound are dropped (no ICMP is modelled). A reboot closes every socket.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from emu.board import board_device
from emu.kernel import Kernel

ROBOT_IP = "192.168.4.1"  # the soft-AP address the robot's sockets answer from
RECVMBOX_SIZE = 6

Addr = tuple[str, int]


@dataclass(frozen=True)
class Datagram:
    """One datagram: when, from where, to where, the bytes."""

    t_ns: int
    src: Addr
    dst: Addr
    data: bytes


class UdpSocket:
    """A bound robot socket (lwIP netconn): a receive mailbox and sendto."""

    def __init__(self, net: UdpNet, port: int) -> None:
        from emu.freertos import xQueueCreate
        self.net = net
        self.port = port
        self.boot = net.k.boot_count
        self.mbox = xQueueCreate(RECVMBOX_SIZE, 0)
        self.mbox.name = f"lwIP udp:{port} recvmbox"

    def recvfrom(self, timeout_ticks: int) -> Datagram | None:
        """The next datagram, waiting up to ``timeout_ticks``; None on a timeout."""
        from emu.freertos import xQueueReceive
        buf: list[Any] = [None]
        if not xQueueReceive(self.mbox, buf, timeout_ticks):
            return None
        return buf[0]

    def sendto(self, ip: str, port: int, data: bytes) -> int:
        """Send ``data`` to (ip, port); the byte count, as lwIP's sendto returns."""
        return self.net._send(Datagram(self.net.k.now_ns, (ROBOT_IP, self.port), (ip, port),
                                       bytes(data)))


class UdpNet:
    """The UDP side of the robot's network (``k.hw["udp"]``)."""

    def __init__(self, k: Kernel) -> None:
        self.k = k
        self.outbox: list[Datagram] = []
        self.inbox_log: list[Datagram] = []
        self.listeners: list[Callable[[Datagram], None]] = []
        self.dropped = 0
        self.sockets: dict[int, UdpSocket] = {}

    # ---------------------------------------------------------------- host side

    def host_send(self, port: int, data: bytes, src: Addr = ("192.168.4.2", 50000),
                  at_ms: float | None = None) -> None:
        """A host at ``src`` sends ``data`` to the robot's UDP ``port``."""
        if not isinstance(data, (bytes, bytearray)):
            raise TypeError(f"a datagram is bytes, not {type(data).__name__}")
        at = self.k.now_ns if at_ms is None else int(round(at_ms * 1e6))
        self.k.call_at(at, self._arrive, int(port), bytes(data), (str(src[0]), int(src[1])),
                       waker=True)

    def sent_to(self, port: int | None = None) -> list[Datagram]:
        """Datagrams the robot sent to ``port`` (None: all)."""
        return [d for d in self.outbox if port is None or d.dst[1] == port]

    def _arrive(self, port: int, data: bytes, src: Addr) -> None:
        from emu.freertos import xQueueSendFromISR
        d = Datagram(self.k.now_ns, src, (ROBOT_IP, port), data)
        self.inbox_log.append(d)
        sock = self.sockets.get(port)
        _lwip(self.k, len(data), sent=False)  # Wi-Fi and lwIP take it in, bound or not
        if sock is None or sock.boot != self.k.boot_count or not xQueueSendFromISR(sock.mbox, d):
            self.dropped += 1
            return
        self.k.event("udp_rx", port=port, nbytes=len(data))

    # ---------------------------------------------------------------- robot side

    def bind(self, port: int) -> UdpSocket | None:
        """A socket on ``port``; None if it is taken in this boot."""
        old = self.sockets.get(port)
        if old is not None and old.boot == self.k.boot_count:
            return None
        sock = self.sockets[port] = UdpSocket(self, port)
        return sock

    def _send(self, d: Datagram) -> int:
        self.outbox.append(d)
        for fn in self.listeners:
            fn(d)
        self.k.event("udp_tx", port=d.dst[1], nbytes=len(d.data))
        _lwip(self.k, len(d.data), sent=True)
        return len(d.data)


def _lwip(k: Kernel, nbytes: int, sent: bool) -> None:
    """The tcpip and wifi tasks' work for one datagram (emu/esp_system_tasks.py); the datagram
    itself is delivered at once, not after that work."""
    from emu.esp_system_tasks import KEY
    st = k.sys.get(KEY)
    if st is not None:
        st.datagram(nbytes, sent)


def robot_udp() -> UdpNet:
    """The running robot's UDP network (created on first use)."""
    return board_device("udp", UdpNet)


def udp_bind(port: int) -> UdpSocket | None:
    """Bind a robot UDP socket on ``port``."""
    return robot_udp().bind(port)


__all__ = ["ROBOT_IP", "Datagram", "UdpNet", "UdpSocket", "robot_udp", "udp_bind"]

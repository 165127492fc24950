"""ESP-IDF system tasks that take CPU from the firmware: wifi, lwIP tcpip, ipc0 and ipc1.

On the chip these run above every firmware task (firmware priorities are 1-10), so each
packet, beacon and cross-core call steals a slice of a core. Here each is a kernel task that
burns a documented cost (``COSTS``) per unit of traffic the emulated robot really has:

* ``wifi`` (priority 23, pinned to core 0, ESP-IDF's Wi-Fi driver task): every 802.11 data
  frame received or sent, and in AP mode every beacon (``BEACON_INTERVAL_NS`` = 100 TU =
  102.4 ms, the default ``wifi_ap_config_t.beacon_interval``).
* ``tcpip`` (priority 18, no affinity: ``CONFIG_LWIP_TCPIP_TASK_AFFINITY_NO_AFFINITY``, the
  ESP-IDF default): every TCP segment in or out, and lwIP's TCP timer (``tcp_tmr``, every
  250 ms while a connection is open) with the delayed ACK it sends for data received since.
* ``ipc0``/``ipc1`` (priority 24, pinned to their core): :func:`esp_ipc_call` runs a function
  on a given core ahead of everything else (the SPI flash driver stops the other core this
  way: ``emu/flash.py``).
* Already elsewhere: ``esp_timer`` (priority 22, core 0, ``emu/timers.py``) and the Arduino
  ``async_tcp`` (priority 10, core 1, ``emu/net.py``).

The path of a host frame: it arrives (``NetEndpoint``) -> ``wifi`` processes its frames ->
``tcpip`` its segments -> AsyncTCP's ``_tcp_recv`` (in ``tcpip``) posts the event to
``async_tcp``'s queue. A robot frame: the sender hands it to lwIP (it does not wait here;
AsyncTCP's ``tcpip_api_call`` would wait for ``tcpip``, a difference only when ``tcpip`` runs on
the other core) -> ``tcpip`` -> ``wifi``; the host's ACK comes back ``HOST_ACK_DELAY_NS`` later
as one small received segment.

Segments: the WebSocket payload plus its header (2/4/10 bytes; host frames are masked, +4),
split at the MSS (``CONFIG_LWIP_TCP_MSS`` = 1436, the ESP-IDF default), each with 40 bytes of
TCP/IP header. A connection is the TCP handshake plus the HTTP upgrade, a disconnect the close
handshake (``CONNECT_RX/TX``, ``DISCONNECT_RX/TX``: estimates of the bytes).

The wake-ups use the kernel directly (no FreeRTOS object), so they add no happens-before edge
between firmware tasks that the race detectors would see (lwIP's internal mailboxes would,
on the chip, order unrelated senders through ``tcpip``; the detectors look for the firmware's
own synchronisation). Per boot (``k.sys``), created when Wi-Fi starts (``wifi``, ``tcpip``)
and at the first IPC call (``ipc0``, ``ipc1``; on the chip they exist from start-up).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from emu.kernel import Kernel, portMAX_DELAY

KEY = "esp_system_tasks"

WIFI_PRIORITY, WIFI_CORE, WIFI_STACK = 23, 0, 6656
TCPIP_PRIORITY, TCPIP_STACK = 18, 3072
IPC_PRIORITY, IPC_STACK = 24, 1024
BEACON_INTERVAL_NS = 102_400_000  # 100 TU of 1024 us
TCP_TMR_NS = 250_000_000  # lwIP TCP_TMR_INTERVAL
HOST_ACK_DELAY_NS = 1_000_000  # a Wi-Fi LAN round trip to the host's ACK (estimate)
TCP_MSS = 1436
TCPIP_HEADER = 40
UDPIP_HEADER = 28
CONNECT_RX = (0, 0, 250)  # SYN, ACK of the SYN-ACK, the HTTP upgrade request (payload bytes)
CONNECT_TX = (0, 130)  # SYN-ACK, the 101 Switching Protocols reply
DISCONNECT_RX = (6, 0)  # the WebSocket close frame, FIN
DISCONNECT_TX = (4, 0)  # the close reply, FIN-ACK


@dataclass(frozen=True)
class Cost:
    """A per-unit CPU cost: ``base_ns`` + ``per_byte_ns`` x bytes, and where it comes from."""

    task: str
    base_ns: int
    per_byte_ns: float
    source: str

    def ns(self, nbytes: int = 0) -> int:
        return self.base_ns + int(self.per_byte_ns * nbytes)


#: Costs by unit of traffic (docs/PLATFORM.md has the same table with its reasoning).
COSTS: dict[str, Cost] = {
    "wifi_rx_frame": Cost("wifi", 25_000, 10.0, "estimate"),
    "wifi_tx_frame": Cost("wifi", 20_000, 10.0, "estimate"),
    "wifi_beacon": Cost("wifi", 15_000, 0.0, "estimate (the 102.4 ms interval is documented)"),
    "tcpip_rx_segment": Cost("tcpip", 30_000, 15.0, "estimate"),
    "tcpip_tx_segment": Cost("tcpip", 30_000, 15.0, "estimate"),
    "tcpip_tcp_tmr": Cost("tcpip", 10_000, 0.0, "estimate (the 250 ms period is lwIP's)"),
    "ipc_call": Cost("ipc", 3_000, 0.0, "estimate"),
}


def tcp_segments(nbytes: int) -> list[int]:
    """TCP payload sizes of ``nbytes`` written to a socket at once (split at the MSS)."""
    n = max(1, -(-nbytes // TCP_MSS))
    return [TCP_MSS] * (n - 1) + [nbytes - TCP_MSS * (n - 1)]


def ws_segments(payload: int, masked: bool) -> list[int]:
    """TCP payload sizes of one WebSocket frame of ``payload`` bytes."""
    head = 2 if payload < 126 else 4 if payload < 65536 else 10
    return tcp_segments(payload + head + (4 if masked else 0))


@dataclass
class WorkStats:
    """What one system task did this boot (tests and summaries)."""

    items: dict[str, int] = field(default_factory=dict)
    cpu_ns: int = 0


class SystemTask:
    """One system task and its work list: (cost, what, then) items run in order."""

    def __init__(self, k: Kernel, name: str, prio: int, core: int | None, stack: int) -> None:
        self.k = k
        self.name = name
        self.items: deque[tuple[int, str, Callable[[], Any] | None]] = deque()
        self.stats = WorkStats()
        self.task = k.create_task(self._run, name, stack, None, prio, core, site="esp-idf",
                                  system=True)

    def describe(self) -> str:
        return f"{self.name} work list ({len(self.items)} pending)"

    def post(self, cost_ns: int, what: str, then: Callable[[], Any] | None = None) -> None:
        """Queue ``cost_ns`` of work (then ``then()`` in this task) and wake the task."""
        self.items.append((cost_ns, what, then))
        t = self.task
        if t.state == "blocked" and t.wait_obj is self:
            self.k.wake(t, True, self)

    def _run(self, _arg: Any) -> None:
        k = self.k
        items = self.items
        stats = self.stats
        while True:
            while items:
                cost, what, then = items.popleft()
                stats.items[what] = stats.items.get(what, 0) + 1
                stats.cpu_ns += cost
                k.cpu_ns(cost)
                if then is not None:
                    then()
            k.block("receive", self, portMAX_DELAY)


class EspSystemTasks:
    """This boot's ESP-IDF system tasks (``k.sys["esp_system_tasks"]``)."""

    def __init__(self, k: Kernel) -> None:
        self.k = k
        self.boot = k.boot_count
        self.wifi: SystemTask | None = None
        self.tcpip: SystemTask | None = None
        self.ipc: list[Any] = []
        self.ap = False
        self.connections = 0
        self.rx_since_tmr = False
        self.beacons = 0
        self._tmr_on = False

    @staticmethod
    def get(k: Kernel) -> EspSystemTasks:
        s = k.sys.get(KEY)
        if s is None:
            s = k.sys[KEY] = EspSystemTasks(k)
        return s

    def _alive(self) -> bool:
        return self.k.sys.get(KEY) is self and self.k.boot_count == self.boot

    # ---- Wi-Fi and lwIP -------------------------------------------------------------------
    def wifi_start(self, ap: bool = True) -> None:
        """esp_wifi_start: the Wi-Fi and lwIP tasks (once per boot); beacons in AP mode."""
        k = self.k
        if self.wifi is None:
            self.tcpip = SystemTask(k, "tcpip", TCPIP_PRIORITY, None, TCPIP_STACK)
            self.wifi = SystemTask(k, "wifi", WIFI_PRIORITY, WIFI_CORE, WIFI_STACK)
        if ap and not self.ap:
            self.ap = True
            k.call_at(k.now_ns + BEACON_INTERVAL_NS, self._beacon)

    @property
    def started(self) -> bool:
        return self.wifi is not None

    def _beacon(self) -> None:
        if not self._alive():
            return
        self.beacons += 1
        self.wifi.post(COSTS["wifi_beacon"].ns(), "beacon")  # type: ignore[union-attr]
        self.k.call_at(self.k.now_ns + BEACON_INTERVAL_NS, self._beacon)

    def receive(self, segments: list[int], deliver: Callable[[], Any] | None = None) -> None:
        """Host segments arrive: ``wifi`` then ``tcpip`` per segment; ``deliver()`` runs in
        ``tcpip`` after the last one (where lwIP calls the receive callback)."""
        if self.wifi is None:
            if deliver is not None:
                deliver()
            return
        wrx, trx = COSTS["wifi_rx_frame"], COSTS["tcpip_rx_segment"]
        tcpip = self.tcpip
        last = len(segments) - 1
        for i, n in enumerate(segments):
            then_tcpip = deliver if i == last else None
            cost = trx.ns(n + TCPIP_HEADER)
            self.wifi.post(wrx.ns(n + TCPIP_HEADER), "rx_frame",
                           lambda c=cost, d=then_tcpip: tcpip.post(c, "rx_segment", d))
        if any(segments):
            self.rx_since_tmr = True

    def transmit(self, segments: list[int]) -> None:
        """Robot segments go out: ``tcpip`` then ``wifi`` per segment; the host ACKs each."""
        if self.wifi is None:
            return
        wtx, ttx = COSTS["wifi_tx_frame"], COSTS["tcpip_tx_segment"]
        wifi = self.wifi
        for n in segments:
            cost = wtx.ns(n + TCPIP_HEADER)
            self.tcpip.post(ttx.ns(n + TCPIP_HEADER), "tx_segment",  # type: ignore[union-attr]
                            lambda c=cost: wifi.post(c, "tx_frame", self._ack_later))
        if any(segments):
            self.rx_since_tmr = False  # the data carries the ACK of what came in

    def datagram(self, nbytes: int, sent: bool) -> None:
        """A UDP datagram of ``nbytes`` sent (``tcpip`` then ``wifi``) or received (``wifi``
        then ``tcpip``); 28 bytes of UDP/IP header, no ACK."""
        if self.wifi is None:
            return
        n = nbytes + UDPIP_HEADER
        tcpip, wifi = self.tcpip, self.wifi
        if sent:
            cost = COSTS["wifi_tx_frame"].ns(n)
            tcpip.post(COSTS["tcpip_tx_segment"].ns(n), "tx_datagram",  # type: ignore[union-attr]
                       lambda: wifi.post(cost, "tx_frame"))
        else:
            cost = COSTS["tcpip_rx_segment"].ns(n)
            wifi.post(COSTS["wifi_rx_frame"].ns(n), "rx_frame",
                      lambda: tcpip.post(cost, "rx_datagram"))  # type: ignore[union-attr]

    def _ack_later(self) -> None:
        self.k.call_at(self.k.now_ns + HOST_ACK_DELAY_NS, self._host_ack)

    def _host_ack(self) -> None:
        if self._alive():
            ack = [0]
            was = self.rx_since_tmr
            self.receive(ack)
            self.rx_since_tmr = was  # a pure ACK needs no ACK

    def connection(self, opened: bool, deliver: Callable[[], Any] | None = None) -> None:
        """A client connected or went (``deliver()`` after its segments came in); lwIP's TCP
        timer runs while one is open."""
        if opened:
            self.receive(list(CONNECT_RX), deliver)
            self.transmit(list(CONNECT_TX))
            self.connections += 1
            if not self._tmr_on and self.wifi is not None:
                self._tmr_on = True
                self.k.call_at(self.k.now_ns + TCP_TMR_NS, self._tcp_tmr)
        else:
            self.receive(list(DISCONNECT_RX), deliver)
            self.transmit(list(DISCONNECT_TX))
            self.connections = max(0, self.connections - 1)

    def _tcp_tmr(self) -> None:
        if not self._alive():
            return
        if self.connections <= 0:
            self._tmr_on = False
            return
        delayed_ack = self.rx_since_tmr
        self.rx_since_tmr = False
        wifi = self.wifi
        then = (lambda: wifi.post(COSTS["wifi_tx_frame"].ns(TCPIP_HEADER),  # type: ignore
                                  "tx_frame")) if delayed_ack else None
        self.tcpip.post(COSTS["tcpip_tcp_tmr"].ns()  # type: ignore[union-attr]
                        + (COSTS["tcpip_tx_segment"].ns(TCPIP_HEADER) if delayed_ack else 0),
                        "tcp_tmr", then)
        self.k.call_at(self.k.now_ns + TCP_TMR_NS, self._tcp_tmr)

    def run_in_wifi_task(self, fn: Callable[[], Any], cost_ns: int = 0) -> None:
        """Run ``fn()`` in the Wi-Fi task after ``cost_ns`` (ESP-NOW's receive/send callbacks
        run there: firmware-tasks.md section 1.1)."""
        if self.wifi is None:
            self.wifi_start(ap=False)
        self.wifi.post(cost_ns, "callback", fn)  # type: ignore[union-attr]

    # ---- IPC ------------------------------------------------------------------------------
    def _ipc_tasks(self) -> list[Any]:
        if not self.ipc:
            from emu.freertos import (
                vQueueAddToRegistry,
                xSemaphoreCreateBinary,
                xSemaphoreCreateMutex,
            )
            for core in (0, 1):
                req, ack, mutex = (xSemaphoreCreateBinary(), xSemaphoreCreateBinary(),
                                   xSemaphoreCreateMutex())
                vQueueAddToRegistry(req, f"ipc{core} request")
                vQueueAddToRegistry(ack, f"ipc{core} ack")
                mutex.name = f"ipc{core} mutex"  # s_ipc_mutex[cpu]: one call at a time
                slot: dict[str, Any] = {"req": req, "ack": ack, "mutex": mutex, "fn": None,
                                        "arg": None, "calls": 0}
                slot["task"] = self.k.create_task(self._ipc_loop, f"ipc{core}", IPC_STACK, slot,
                                                  IPC_PRIORITY, core, site="esp-idf",
                                                  system=True)
                self.ipc.append(slot)
        return self.ipc

    def _ipc_loop(self, slot: dict[str, Any]) -> None:
        from emu.freertos import xSemaphoreGive, xSemaphoreTake
        k = self.k
        while True:
            xSemaphoreTake(slot["req"], portMAX_DELAY)
            fn, arg = slot["fn"], slot["arg"]
            slot["calls"] += 1
            k.cpu_ns(COSTS["ipc_call"].ns())
            xSemaphoreGive(slot["ack"])  # IPC_WAIT_FOR_START: the caller goes on now
            fn(arg)

    def ipc_call(self, cpu: int, fn: Callable[[Any], Any], arg: Any) -> int:
        """esp_ipc_call: run ``fn(arg)`` in ``ipc<cpu>``; return once it has started."""
        from emu.freertos import xSemaphoreGive, xSemaphoreTake
        if cpu not in (0, 1):
            self.k._misuse(f"esp_ipc_call: cpu_id {cpu} is not 0 or 1")
        slot = self._ipc_tasks()[cpu]
        xSemaphoreTake(slot["mutex"], portMAX_DELAY)
        slot["fn"], slot["arg"] = fn, arg
        xSemaphoreGive(slot["req"])
        xSemaphoreTake(slot["ack"], portMAX_DELAY)
        xSemaphoreGive(slot["mutex"])
        return 0


def system_tasks(k: Kernel | None = None) -> EspSystemTasks:
    """This boot's system tasks of ``k`` (default: the running kernel)."""
    if k is None:
        from emu.kernel import current_kernel
        k = current_kernel()
    return EspSystemTasks.get(k)


def socket_traffic(k: Kernel, sent: int = 0, received: int = 0) -> None:
    """Bytes a socket outside ``NetEndpoint`` (port 81's httpd) sent or received: the same
    per-segment work for ``tcpip`` and ``wifi`` (nothing before Wi-Fi starts)."""
    st = k.sys.get(KEY)
    if st is None or not st.started:
        return
    if received:
        st.receive(tcp_segments(received))
    if sent:
        st.transmit(tcp_segments(sent))


def esp_wifi_start(ap: bool = True) -> int:
    """The Wi-Fi driver starts (its task, lwIP's, the AP's beacons); ESP_OK."""
    system_tasks().wifi_start(ap)
    return 0


def esp_ipc_call(cpu_id: int, func: Callable[[Any], Any], arg: Any) -> int:
    """Run ``func(arg)`` on ``cpu_id`` in its IPC task (priority 24); ESP_OK once it started."""
    return system_tasks().ipc_call(cpu_id, func, arg)


__all__ = ["BEACON_INTERVAL_NS", "COSTS", "Cost", "EspSystemTasks", "esp_ipc_call",
           "esp_wifi_start", "socket_traffic", "system_tasks", "tcp_segments", "ws_segments"]

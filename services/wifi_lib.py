"""WiFiLib: the legacy UDP telemetry sender (raw PosePkt / LidarPkt), with its two UDP tasks.

What the spec gives (firmware-tasks.md section 1, firmware-config.md section 6, firmware-locking.md
H21, serial-log.md WiFiLib.cpp): tasks ``wifi`` (priority 3), ``udp_rx`` and ``udp_tx``
(priority 2), 8192-byte PSRAM stacks (WiFiLib.cpp:12, :74, :76); the compile-time ``BugBotNet``
UDP ports 45100/45102; ``UDP RX (register) listening on %u`` from the UDP receive task (:88);
the sends happen inside a critical section (:187-194, H21). In the firmware nothing calls it
(``WiFiLib::start`` has no caller, WiFiGlue does not start it either): the ``shipped`` build
never runs it.

Where the spec is silent, the choices here (each a named constant): the robot listens for
registrations on ``RX_PORT`` 45100 and a datagram there registers its sender; telemetry goes
to the registered host's address at ``TX_PORT`` 45102; ``udp_tx`` sends every
1000/``udp_hz`` ms (RobotConfig ``udp_hz`` = 50, unused by the shipped build); PosePkt is the
20-byte pose layout and LidarPkt the legacy LiDAR header A (protocol-ws.md section 2.2, the
layouts the host UIs still decode); both tasks on core 1, with the other service tasks.
`begin_udp` starts the two UDP tasks on the network WiFiService already brought up;
``start``'s own Wi-Fi bring-up (the ``wifi`` task with the BugBotNet credentials and static
IPs, whose values the spec does not give) is not ported, so its AP/STA/mDNS lines never print.
H21 is reproduced: the packet is built and sent while ``mux_`` is held, so each send's cost
runs with interrupts masked on core 1; fix ``h21`` builds the packets inside the section and
sends them after it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from emu.arduino import millis
from emu.freertos import (
    cpu_us,
    pdMS_TO_TICKS,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMAX_DELAY,
    portMUX_TYPE,
    vTaskDelay,
)
from emu.udp_net import udp_bind
from services.costs import Cost
from services.fixes import FAITHFUL, FirmwareFixes
from services.net.ws_packets import LidarPacket, PosePacket
from services.util.c_printf import serial_printf
from services.util.task_util import CreateTaskPSRAM

RX_PORT = 45100
TX_PORT = 45102
TASK_STACK = 8192
RX_PRIO = 2
TX_PRIO = 2
TASK_CORE = 1
DEFAULT_UDP_HZ = 50

COSTS: dict[str, Cost] = {
    "udp.pose_pkt": Cost(10.0, 1, "PosePkt build from the pose callback (20 bytes)"),
    "udp.lidar_pkt": Cost(12.0, 2, "LidarPkt build from the lidar callback (76 bytes)"),
    "udp.sendto": Cost(45.0, 5, "lwip_sendto of one small datagram: pbuf alloc, copy, UDP/IP "
                       "headers, the hand-off to the Wi-Fi driver's queue"),
    "udp.register": Cost(8.0, 1, "recvfrom return and the sender address copy"),
}
"""CPU cost of each WiFiLib path (estimates at 240 MHz)."""


def _cost(name: str) -> None:
    c = COSTS[name]
    cpu_us(c.us, c.jitter_us)


PoseGetter = Callable[[list[float]], bool]  # out: x_mm, y_mm, yaw_deg
LidarGetter = Callable[[list[Any]], bool]  # out: row, vmask, hz, xw[8], yw[8]


class WiFiLib:
    """The legacy UDP telemetry: register listener and periodic PosePkt/LidarPkt sender."""

    def __init__(self, fixes: FirmwareFixes = FAITHFUL) -> None:
        self.fixes = fixes
        self.mux_ = portMUX_TYPE("WiFiLib.mux_")
        self.get_pose: PoseGetter | None = None
        self.get_lidar: LidarGetter | None = None
        self.dest_: tuple[str, int] | None = None  # the registered host (ip, TX_PORT)
        self.period_ms = 1000 // DEFAULT_UDP_HZ
        self.pose_seq_ = 0
        self.lidar_seq_ = 0
        self.rx_task: Any = None
        self.tx_task: Any = None
        self.sock: Any = None
        self.sent = 0

    def set_callbacks(self, get_pose: PoseGetter | None, get_lidar: LidarGetter | None) -> None:
        """The data sources (WiFiGlue's adapters)."""
        self.get_pose, self.get_lidar = get_pose, get_lidar

    def begin_udp(self, udp_hz: int = DEFAULT_UDP_HZ) -> bool:
        """Bind the register port and create ``udp_rx`` and ``udp_tx``; true if both run."""
        self.period_ms = 1000 // udp_hz if udp_hz > 0 else 1000
        self.sock = udp_bind(RX_PORT)
        if self.sock is None:
            return False
        rx: list[Any] = [None]
        tx: list[Any] = [None]
        ok = CreateTaskPSRAM(self._rx, "udp_rx", TASK_STACK, None, RX_PRIO, TASK_CORE, rx)
        ok = CreateTaskPSRAM(self._tx, "udp_tx", TASK_STACK, None, TX_PRIO, TASK_CORE, tx) and ok
        self.rx_task, self.tx_task = rx[0], tx[0]
        return ok

    def _rx(self, _arg: Any) -> None:
        """udp_rx: any datagram on RX_PORT registers its sender as the telemetry host."""
        serial_printf("UDP RX (register) listening on %u\n", RX_PORT)
        while True:
            d = self.sock.recvfrom(portMAX_DELAY)
            if d is None:
                continue
            _cost("udp.register")
            portENTER_CRITICAL(self.mux_)
            self.dest_ = (d.src[0], TX_PORT)
            portEXIT_CRITICAL(self.mux_)

    def _tx(self, _arg: Any) -> None:
        """udp_tx: every period, PosePkt and (when the lidar getter has data) LidarPkt."""
        pose: list[float] = [0.0, 0.0, 0.0]
        lidar: list[Any] = [0, 0, 0, [0.0] * 8, [0.0] * 8]
        while True:
            vTaskDelay(pdMS_TO_TICKS(self.period_ms))
            have_pose = self.get_pose is not None and self.get_pose(pose)
            have_lidar = self.get_lidar is not None and self.get_lidar(lidar)
            portENTER_CRITICAL(self.mux_)  # H21: the sends below run inside this section
            dest = self.dest_
            out: list[bytes] = []
            if dest is not None and have_pose:
                _cost("udp.pose_pkt")
                out.append(PosePacket(self.pose_seq_, millis(), pose[0], pose[1],
                                      pose[2]).pack())
                self.pose_seq_ += 1
                if not self.fixes.h21:
                    self._send(dest, out.pop())
            if dest is not None and have_lidar:
                _cost("udp.lidar_pkt")
                row, vmask, hz, xw, yw = lidar
                out.append(LidarPacket(self.lidar_seq_, millis(), row, vmask, hz, tuple(xw),
                                       tuple(yw)).pack())
                self.lidar_seq_ += 1
                if not self.fixes.h21:
                    self._send(dest, out.pop())
            portEXIT_CRITICAL(self.mux_)
            for pkt in out:  # fix h21: the packets built inside, sent after the section
                assert dest is not None
                self._send(dest, pkt)

    def _send(self, dest: tuple[str, int], pkt: bytes) -> None:
        _cost("udp.sendto")
        self.sock.sendto(dest[0], dest[1], pkt)
        self.sent += 1

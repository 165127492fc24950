"""The ESP-NOW radio seen from both sides: the robot's esp_now_* calls and a host dongle's air.

Robot side (the firmware's EspNowService): ``esp_now_init``, ``esp_now_register_recv_cb``,
``esp_now_add_peer`` and ``esp_now_send`` with ESP-IDF's C names, through :func:`robot_air`.
Host side (tests, the scenario's ``espnow`` timeline entries): ``air.transmit(frame, mac,
at_ms)`` puts a frame on the air; ``air.outbox`` holds every frame the robot sent, with its time
and destination MAC (``BROADCAST`` for beacons), and ``listeners`` see each as it goes out.

On the chip the receive callback runs in the Wi-Fi driver task (core 0, priority 23,
firmware-tasks.md section 1.1); here it runs as an interrupt-like event on core 0 at the
frame's arrival, so it preempts what core 0 runs, as that task would; the Wi-Fi task's own
work for each frame received or sent is charged to it (emu/esp_system_tasks.py, started at
``esp_now_init``). A frame sent while the radio is not up (no ``esp_now_init`` in this
boot, or not on the robot's channel) is lost, as on the air.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from emu.board import board_device
from emu.kernel import Kernel

ESP_OK = 0
ESP_FAIL = -1
ESP_ERR_ESPNOW_NOT_INIT = 0x3066
ESP_ERR_ESPNOW_ARG = 0x3067
ESP_NOW_MAX_DATA_LEN = 250
ESP_NOW_ETH_ALEN = 6
BROADCAST = b"\xff" * ESP_NOW_ETH_ALEN
WIFI_CORE = 0  # the Wi-Fi driver task's core (ESP-IDF default)


@dataclass(frozen=True)
class AirFrame:
    """One frame on the air: when, from which MAC, to which MAC, the bytes, the channel."""

    t_ns: int
    src: bytes
    dst: bytes
    data: bytes
    channel: int


def _mac(mac: bytes | str) -> bytes:
    """A MAC as 6 bytes, from bytes or 12 hex digits (separators allowed)."""
    if isinstance(mac, str):
        text = mac.replace(":", "").replace("-", "")
        try:
            raw = bytes.fromhex(text)
        except ValueError:
            raise ValueError(f"MAC {mac!r} is not 12 hex digits") from None
    else:
        raw = bytes(mac)
    if len(raw) != ESP_NOW_ETH_ALEN:
        raise ValueError(f"a MAC has 6 bytes, not {len(raw)} ({mac!r})")
    return raw


class EspNowAir:
    """The radio channel between the robot and host dongles (``k.hw["espnow"]``)."""

    def __init__(self, k: Kernel, robot_mac: bytes = bytes.fromhex("240AC4A1B2C3")) -> None:
        self.k = k
        self.robot_mac = robot_mac
        self.outbox: list[AirFrame] = []
        self.inbox_log: list[AirFrame] = []
        self.listeners: list[Callable[[AirFrame], None]] = []
        self.lost = 0
        self._recv_cb: Callable[[bytes, bytes], None] | None = None
        self._boot = -1
        self.channel = 0
        self.peers: set[bytes] = set()

    # ---------------------------------------------------------------- host side

    def transmit(self, frame: bytes, mac: bytes | str, at_ms: float | None = None,
                 channel: int | None = None) -> None:
        """A dongle with MAC ``mac`` sends ``frame`` (on the robot's channel unless given)."""
        if not isinstance(frame, (bytes, bytearray)):
            raise TypeError(f"an ESP-NOW frame is bytes, not {type(frame).__name__}")
        if len(frame) > ESP_NOW_MAX_DATA_LEN:
            raise ValueError(f"ESP-NOW frame of {len(frame)} bytes exceeds "
                             f"{ESP_NOW_MAX_DATA_LEN}")
        src = _mac(mac)
        at = self.k.now_ns if at_ms is None else int(round(at_ms * 1e6))
        self.k.call_at(at, self._arrive, src, bytes(frame), channel, waker=True)

    def sent_to(self, mac: bytes | str | None = None) -> list[AirFrame]:
        """Frames the robot sent to ``mac`` (including broadcasts); None: all."""
        want = None if mac is None else _mac(mac)
        return [f for f in self.outbox if want is None or f.dst in (want, BROADCAST)]

    def _up(self) -> bool:
        return self._recv_cb is not None and self._boot == self.k.boot_count

    def _arrive(self, src: bytes, data: bytes, channel: int | None) -> None:
        ch = self.channel if channel is None else channel
        self.inbox_log.append(AirFrame(self.k.now_ns, src, self.robot_mac, data, ch))
        if not self._up() or ch != self.channel:
            self.lost += 1
            return
        cb = self._recv_cb
        assert cb is not None
        self.k.event("espnow_rx", nbytes=len(data))
        self.k.raise_interrupt(WIFI_CORE, cb, src, data, name="wifi_espnow_rx")
        _wifi_cost(self.k, "wifi_rx_frame", len(data))

    # ---------------------------------------------------------------- robot side

    def init(self, channel: int) -> int:
        """esp_now_init on ``channel`` (the STA radio is on it, unassociated)."""
        self._boot = self.k.boot_count
        self._recv_cb = None
        self.peers = set()
        self.channel = channel
        from emu.esp_system_tasks import system_tasks
        system_tasks(self.k).wifi_start(ap=False)  # the radio's task, no AP: no beacons
        return ESP_OK

    def register_recv_cb(self, cb: Callable[[bytes, bytes], None]) -> int:
        if self._boot != self.k.boot_count:
            return ESP_ERR_ESPNOW_NOT_INIT
        self._recv_cb = cb
        return ESP_OK

    def add_peer(self, mac: bytes) -> int:
        if self._boot != self.k.boot_count:
            return ESP_ERR_ESPNOW_NOT_INIT
        self.peers.add(bytes(mac))
        return ESP_OK

    def send(self, mac: bytes, data: bytes) -> int:
        """esp_now_send: queued to the air at once (the send callback is not modelled)."""
        if self._boot != self.k.boot_count:
            return ESP_ERR_ESPNOW_NOT_INIT
        if len(data) > ESP_NOW_MAX_DATA_LEN or len(mac) != ESP_NOW_ETH_ALEN:
            return ESP_ERR_ESPNOW_ARG
        f = AirFrame(self.k.now_ns, self.robot_mac, bytes(mac), bytes(data), self.channel)
        self.outbox.append(f)
        for fn in self.listeners:
            fn(f)
        self.k.event("espnow_tx", nbytes=len(data))
        _wifi_cost(self.k, "wifi_tx_frame", len(data))
        return ESP_OK


def _wifi_cost(k: Kernel, unit: str, payload: int) -> None:
    """The Wi-Fi task's work for one ESP-NOW frame (emu/esp_system_tasks.py: an action frame
    of ``payload`` bytes plus its 802.11 header and the vendor element, ~43 bytes)."""
    from emu.esp_system_tasks import COSTS, KEY
    st = k.sys.get(KEY)
    if st is not None and st.wifi is not None:
        st.wifi.post(COSTS[unit].ns(payload + 43), unit.replace("wifi_", "espnow_"))


def robot_air() -> EspNowAir:
    """The running robot's ESP-NOW air (created on first use)."""
    return board_device("espnow", EspNowAir)


def esp_now_init(channel: int) -> int:
    """esp_now_init (with the channel the firmware set with esp_wifi_set_channel)."""
    return robot_air().init(channel)


def esp_now_register_recv_cb(cb: Callable[[bytes, bytes], None]) -> int:
    """The receive callback ``cb(src_mac, data)``, run on the Wi-Fi core."""
    return robot_air().register_recv_cb(cb)


def esp_now_add_peer(mac: bytes) -> int:
    return robot_air().add_peer(mac)


def esp_now_send(mac: bytes, data: bytes) -> int:
    return robot_air().send(mac, data)


def esp_wifi_get_mac() -> bytes:
    """The station MAC of the robot's radio."""
    return robot_air().robot_mac


__all__ = ["BROADCAST", "ESP_OK", "AirFrame", "EspNowAir", "esp_now_add_peer", "esp_now_init",
           "esp_now_register_recv_cb", "esp_now_send", "esp_wifi_get_mac", "robot_air"]

"""WebWS and WiFiService over the in-process network: start timings, net_tx, incoming frames."""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import pytest

from emu import Kernel
from emu.arduino import delay, millis
from emu.freertos import (
    cpu_us,
    vTaskDelay,
    vTaskDelete,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskCreatePinnedToCore,
)
from emu.kernel import current_kernel
from emu.net import NetEndpoint
from services.board_power_lib import BoardPowerLib
from services.core.odometry_lib import Pose2D
from services.core.pose_bus import PoseBus
from services.net.web_ws import WebWS
from services.net.ws_codec import decode_outgoing, encode_control, encode_vector
from services.net.ws_packets import (
    MAGIC_VECTOR_LOWER_XV,
    MAGIC_VECTOR_SEED,
    LidarPacket,
    MapHeader,
    PosePacket,
    decode_web_ui_binary,
)
from services.net.ws_text import BatteryText
from services.wifi_service import WiFiService


@dataclass
class FakeMotion:
    """Records the command calls and the task they ran in."""

    calls: list[tuple[str, tuple, str, int]] = field(default_factory=list)

    def _rec(self, name: str, args: tuple) -> None:
        k = current_kernel()
        self.calls.append((name, args, k.current_task.name, k.now_ns))

    def set_command(self, d: int, speed: float) -> None:
        self._rec("control", (d, speed))

    def set_command_vec(self, lon: float, lat: float, rot: float) -> None:
        self._rec("vector", (lon, lat, rot))


@dataclass
class Net:
    k: Kernel
    net: NetEndpoint
    ws: WebWS
    wifi: WiFiService
    motion: FakeMotion
    pose: PoseBus
    ok: list[bool]


def run_net(until_ms: float, *, telemetry_hz: int = 5, ap_pass: str = "bugbot123",
            extra: Callable[[Net], None] | None = None,
            host: Callable[[NetEndpoint], None] | None = None, sleeping: bool = False) -> Net:
    """Boot a firmware fragment: pose bus, power, WebWS and WiFiService.start_with_telemetry."""
    k = Kernel(seed=0)
    net = NetEndpoint(k)
    net.auto_connect.append(1)
    k.hw["net"] = net
    n = Net(k, net, WebWS(), WiFiService(), FakeMotion(), PoseBus(), [])
    n.wifi.sleep_guard = lambda: sleeping  # g_sleepEntryInProgress
    if host is not None:
        host(net)

    def app() -> None:
        k.pins.set_analog(3, lambda: 2200)
        power = BoardPowerLib()
        power.begin()
        n.pose.update(Pose2D(0.0, 0.0, 1.0))
        n.wifi.configure(False, True, "", "", False, "bugbot_setup", ap_pass, 15000)
        n.ok.append(n.wifi.start_with_telemetry(n.ws, n.pose, None, n.motion, power,
                                                telemetry_hz, telemetry_hz))
        if extra is not None:
            extra(n)
    k.run(app, until_ms=until_ms)
    return n


def poses(n: Net) -> list[tuple[int, PosePacket]]:
    out = []
    for s in n.net.outbox:
        if isinstance(s.frame, bytes) and len(s.frame) == 20:
            p = decode_outgoing(s.frame)
            assert isinstance(p, PosePacket)
            out.append((s.t_ns, p))
    return out


def test_wifi_start_timings_and_tasks() -> None:
    n = run_net(1000)
    assert n.ok == [True]
    by = {t.name: t for t in n.k.tasks}
    tcp, tx = by["async_tcp"], by["net_tx"]
    assert (tcp.affinity, tcp.base_prio, tcp.stack_bytes) == (1, 10, 16384)
    assert (tx.affinity, tx.base_prio, tx.stack_bytes, tx.caps) == (1, 2, 12288, "psram")
    ap = next(t for t, line in zip(n.k.log_times, n.k.log, strict=True)
              if line == "[WiFi] AP up: 192.168.4.1")
    assert ap == 650_000_000  # stop: 5 x 100 ms, +100 ms, AP-only mode +50 ms
    assert n.ws.client_count() == 1
    assert n.k.log == ["[WiFi] stop(): before mode=0 status=254",
                       "[WiFi] stop(): after mode=0 status=254",
                       "[WiFi] AP: SSID='bugbot_setup'", "[WiFi] AP up: 192.168.4.1",
                       "[WiFi] TX task started (pose=5 Hz, lidar=5 Hz)",
                       "[WS] CONNECT id=1 ip=192.168.4.2 t=650 clients=1"]


def test_wifi_start_fails_with_a_short_ap_password() -> None:
    n = run_net(1000, ap_pass="short")
    assert n.ok == [False]
    assert n.k.log[-1] == "[WiFi] AP start FAILED"
    assert "async_tcp" not in {t.name for t in n.k.tasks}
    assert "net_tx" not in {t.name for t in n.k.tasks}


def test_telemetry_pose_rate_order_and_battery() -> None:
    n = run_net(10_800)
    ps = poses(n)
    t0 = 650e6  # net_tx starts with the server
    times = [t for t, _ in ps]
    assert times[0] == pytest.approx(t0 + 200e6, abs=1e6)
    gaps = [(b - a) / 1e6 for a, b in zip(times, times[1:], strict=False)]
    assert len(gaps) >= 3
    assert all(abs(g - 200) <= 5 for g in gaps)
    seqs = [p.seq for _, p in ps]
    assert seqs == list(range(len(ps)))
    assert ps[3][1].t_ms == pytest.approx(ps[3][0] / 1e6, abs=1)
    assert ps[0][1].yaw_deg == pytest.approx(57.2958, abs=1e-3)
    texts = [(s.t_ns, s.frame) for s in n.net.outbox if isinstance(s.frame, str)]
    assert len(texts) == 1
    bt = decode_outgoing(texts[0][1])
    assert isinstance(bt, BatteryText) and bt.volts == pytest.approx(2200 / 4095 * 6.6 + 0.18,
                                                                      abs=0.006)
    assert texts[0][0] == pytest.approx(t0 + 10_000e6, abs=5e6)
    both = [s for s in n.net.outbox if abs(s.t_ns - texts[0][0]) < 1e6]
    assert isinstance(both[0].frame, bytes) and isinstance(both[-1].frame, str)  # pose first


def test_telemetry_catches_up_after_a_stall() -> None:
    def extra(n: Net) -> None:
        def hog(_: Any) -> None:
            vTaskDelay(1500 - millis())
            cpu_us(600_000)  # a busy higher-priority task on core 1 for 0.6 s
            vTaskDelete(None)
        xTaskCreatePinnedToCore(hog, "hog", 2048, None, 5, None, 1)
    n = run_net(2600, extra=extra)
    times = [t / 1e6 for t, _ in poses(n)]
    after = [t for t in times if t > 2099]
    assert after[0] == pytest.approx(2100, abs=6)
    burst = [b - a for a, b in zip(after[:3], after[1:3], strict=False)]
    assert len(burst) == 2
    assert all(4 <= g <= 6 for g in burst)  # one missed pose per 5 ms pass


def test_pose_dropped_when_send_mutex_is_busy() -> None:
    def extra(n: Net) -> None:
        def holder(_: Any) -> None:
            vTaskDelay(1040 - millis())  # a camera-like sender holds sendMtx_ at 1050 ms
            xSemaphoreTake(n.ws.send_mtx_, 1000)
            delay(40)
            xSemaphoreGive(n.ws.send_mtx_)
            vTaskDelete(None)
        xTaskCreatePinnedToCore(holder, "cam", 2048, None, 1, None, 0)
    n = run_net(1300, extra=extra)
    assert n.ws.stats.dropped_binary == 1
    seqs = [p.seq for _, p in poses(n)]
    assert 1 not in seqs and 0 in seqs and 2 in seqs


def test_no_client_no_send_but_seq_runs_on() -> None:
    def host(net: NetEndpoint) -> None:
        net.auto_connect.clear()
        net.connect(1, at_ms=1500)
    n = run_net(1700, host=host)
    ps = poses(n)
    assert ps and ps[0][1].seq >= 3 and ps[0][0] > 1500e6


def test_incoming_frames_run_in_async_tcp() -> None:
    frames: list[bytes | str] = [
        encode_control(1, 1, 0.5),
        encode_control(2, 9, 0.5),  # dir > 6: passed on, MotionService ignores it
        encode_vector(3, 0.1, 0.2, 0.3),
        encode_vector(4, 0.1, 0.0, 0.0, magic=MAGIC_VECTOR_LOWER_XV),
        encode_vector(5, 0.0, 0.0, -0.4, magic=MAGIC_VECTOR_SEED),
        encode_vector(6, 1, 1, 1, magic=0x1234),  # bad magic: ignored
        struct.pack("<HIB", 0x4242, 7, 1),  # short control: ignored
        b"",
        '{"log":0.5,"lat":0,"rot":-0.2}',
        "not json at all",
    ]

    def host(net: NetEndpoint) -> None:
        for i, f in enumerate(frames):
            net.inject(f, 1, at_ms=700 + 10 * i)
    ws_text: list[Any] = []

    def extra(n: Net) -> None:
        n.ws.on_text(lambda cmd: ws_text.append(cmd))
    n = run_net(900, host=host, extra=extra)
    calls = [(name, args) for name, args, _, _ in n.motion.calls]
    assert calls == [("control", (1, 0.5)), ("control", (9, 0.5)),
                     ("vector", pytest.approx((0.1, 0.2, 0.3))),
                     ("vector", pytest.approx((0.1, 0.0, 0.0))),
                     ("vector", pytest.approx((0.0, 0.0, -0.4))),
                     ("vector", pytest.approx((0.5, 0.0, -0.2)))]  # text: the vector callback
    assert {task for _, _, task, _ in n.motion.calls} == {"async_tcp"}
    assert (n.ws.stats.rx_rejected, n.ws.stats.rx_ignored) == (3, 1)  # b"": len == 0, skipped
    assert ws_text == []  # a text vector never reaches the text callback


def test_connect_and_disconnect_callbacks() -> None:
    events: list[tuple[str, int]] = []

    def host(net: NetEndpoint) -> None:
        net.connect(2, at_ms=800)
        net.disconnect(1, at_ms=900)
        net.disconnect(2, at_ms=1000)

    def extra(n: Net) -> None:
        n.ws.on_connect(lambda: events.append(("connect", n.ws.client_count())))
        n.ws.on_disconnect(lambda: events.append(("disconnect", n.ws.client_count())))
    n = run_net(1100, host=host, extra=extra)
    assert events == [("connect", 1), ("disconnect", 0)]
    assert [line for line in n.k.log if line.startswith("[WS]")] == [
        "[WS] CONNECT id=1 ip=192.168.4.2 t=650 clients=1",
        "[WS] CONNECT id=2 ip=192.168.4.3 t=800 clients=2",
        "[WS] DISCONNECT id=1 t=900 clients=1", "[WS] DISCONNECT id=2 t=1000 clients=0"]
    assert n.ws.last_disconnect_ms() == 1000


@pytest.mark.parametrize("pad", [False, True])
def test_h24_snapshot_and_map_sends_are_misread_unless_padded(pad: bool) -> None:
    def extra(n: Net) -> None:
        n.ws.pad_ambiguous = pad
        delay(300)
        n.ws.send_snapshot(1, millis(), 4, b"12345")  # 15 + 5 = 20 bytes
        hdr = MapHeader(2, millis(), 0.0, 0.0, 0.0, 0, 0, 50, 10, 10)
        n.ws.send_map_delta(hdr, ((1, 1, 100), (1, 2, 100), (1, 3, 100)))  # 35 + 9 = 44
    n = run_net(1000, extra=extra)
    sent = [s.frame for s in n.net.outbox if isinstance(s.frame, bytes)
            and s.frame[:2] in (b"MI", b"DM")]
    assert [len(f) for f in sent] == ([21, 45] if pad else [20, 44])
    read = [decode_web_ui_binary(f) for f in sent]
    if pad:
        assert read == [None, None]  # ignored by the length-only client
    else:
        assert isinstance(read[0], PosePacket) and isinstance(read[1], LidarPacket)


def test_text_vectors_take_the_vector_callback_with_its_sleep_entry_guard() -> None:
    def host(net: NetEndpoint) -> None:
        net.inject('{"log":0.5,"lat":0,"rot":-0.2}', 1, at_ms=700)
        net.inject(encode_vector(1, 0.1, 0.0, 0.0), 1, at_ms=710)
    awake = run_net(800, host=host)
    assert [c[0] for c in awake.motion.calls] == ["vector", "vector"]
    asleep = run_net(800, host=host, sleeping=True)
    assert asleep.motion.calls == []  # both dropped while a sleep entry is in progress

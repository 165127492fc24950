"""ESP-IDF system tasks: wifi, tcpip and ipc0/ipc1 take CPU in proportion to the traffic, at their
priorities and cores, and show in the trace."""

from __future__ import annotations

import pytest

from emu.esp_system_tasks import (
    BEACON_INTERVAL_NS,
    COSTS,
    HOST_ACK_DELAY_NS,
    TCPIP_HEADER,
    esp_ipc_call,
    socket_traffic,
    system_tasks,
    tcp_segments,
    ws_segments,
)
from emu.freertos import portMAX_DELAY, vTaskDelay, xTaskCreatePinnedToCore
from emu.kernel import Kernel, current_kernel
from emu.net import NetEndpoint
from emu.trace import Recorder, analyze

MS = 1_000_000


def _server(k: Kernel, seen: list, *, system_tasks_on: bool = True) -> NetEndpoint:
    net = NetEndpoint(k)
    net.system_tasks = system_tasks_on
    k.hw["net"] = net

    def handler(kind: str, client: int, data) -> None:
        seen.append((current_kernel().now_ns, kind, data))

    def app_main() -> None:
        net.start_server(handler)
        while True:
            vTaskDelay(1000)
    k._test_app = app_main
    return net


def _run(k: Kernel, until_ms: float) -> None:
    k.run(None if k._booted else k._test_app, until_ms=until_ms)
    assert k.failed is None, k.failed


def _traffic_cpu(n_frames: int, size: int) -> tuple[int, int, dict, dict]:
    k = Kernel(seed=0)
    seen: list = []
    net = _server(k, seen)
    net.connect(1, at_ms=10)
    for i in range(n_frames):
        net.inject(bytes(size), 1, at_ms=20 + 5 * i)
    _run(k, 20 + 5 * n_frames + 30)
    st = system_tasks(k)
    beacons = st.beacons * COSTS["wifi_beacon"].ns()
    assert [s[1] for s in seen] == ["connect"] + ["data"] * n_frames
    return (st.wifi.stats.cpu_ns - beacons, st.tcpip.stats.cpu_ns, st.wifi.stats.items,
            st.tcpip.stats.items)


def test_cpu_is_proportional_to_the_traffic() -> None:
    w10, t10, wi10, ti10 = _traffic_cpu(10, 100)
    w20, t20, wi20, ti20 = _traffic_cpu(20, 100)
    # the connection's handshake and lwIP's TCP timer are the same in both runs
    per_frame_w = (w20 - w10) / 10
    per_frame_t = (t20 - t10) / 10
    seg = ws_segments(100, masked=True)[0] + TCPIP_HEADER
    assert per_frame_w == COSTS["wifi_rx_frame"].ns(seg)
    assert per_frame_t == COSTS["tcpip_rx_segment"].ns(seg)
    assert wi20["rx_frame"] - wi10["rx_frame"] == 10
    assert ti20["rx_segment"] - ti10["rx_segment"] == 10
    # bigger frames cost more per byte, and a frame over the MSS is two segments
    wb, tb, wib, _ = _traffic_cpu(10, 3000)
    assert wib["rx_frame"] - wi10["rx_frame"] == 10 * (3 - 1)  # 3 segments each, not 1
    assert tb > t10 and wb > w10


def test_a_host_frame_reaches_async_tcp_after_wifi_and_tcpip() -> None:
    k = Kernel(seed=0)
    seen: list = []
    net = _server(k, seen)
    net.connect(1, at_ms=10)
    net.inject(b"\x01" * 20, 1, at_ms=50)
    _run(k, 60)
    t_data = [t for t, kind, _ in seen if kind == "data"][0]
    seg = 20 + 6 + TCPIP_HEADER
    assert t_data - 50 * MS == COSTS["wifi_rx_frame"].ns(seg) + COSTS["tcpip_rx_segment"].ns(seg)
    # without the system tasks the event is in the queue at once
    k2 = Kernel(seed=0)
    seen2: list = []
    net2 = _server(k2, seen2, system_tasks_on=False)
    net2.connect(1, at_ms=10)
    net2.inject(b"\x01" * 20, 1, at_ms=50)
    _run(k2, 60)
    assert [t for t, kind, _ in seen2 if kind == "data"] == [50 * MS]
    assert not any(t.name in ("wifi", "tcpip") for t in k2.tasks)


def test_sending_costs_tcpip_then_wifi_and_the_host_acks() -> None:
    k = Kernel(seed=0)
    seen: list = []
    net = _server(k, seen)
    net.connect(1, at_ms=10)

    def sender(_arg) -> None:
        vTaskDelay(100)
        net.send(b"\x02" * 50, 1)
        while True:
            vTaskDelay(1000)
    app = k._test_app

    def app_main() -> None:
        xTaskCreatePinnedToCore(sender, "sender", 4096, None, 2, None, 1)
        app()
    k._test_app = app_main
    _run(k, 99)
    st = system_tasks(k)
    w0, t0 = dict(st.wifi.stats.items), dict(st.tcpip.stats.items)
    _run(k, 100 + 0.5)
    assert st.tcpip.stats.items["tx_segment"] == t0.get("tx_segment", 0) + 1
    assert st.wifi.stats.items["tx_frame"] == w0.get("tx_frame", 0) + 1
    rx = st.wifi.stats.items.get("rx_frame", 0)
    _run(k, 100 + HOST_ACK_DELAY_NS / MS + 0.5)
    assert st.wifi.stats.items["rx_frame"] == rx + 1  # the host's ACK


def test_beacons_every_102_4_ms_and_the_tasks_as_esp_idf_makes_them() -> None:
    k = Kernel(seed=0)
    rec = Recorder(threaded=False)
    k.attach(rec)
    _server(k, [])
    _run(k, 1100)
    st = system_tasks(k)
    assert st.beacons == (1100 * MS) // BEACON_INTERVAL_NS
    tasks = {t.name: t for t in k.tasks}
    assert (tasks["wifi"].prio, tasks["wifi"].affinity) == (23, 0)
    assert (tasks["tcpip"].prio, tasks["tcpip"].affinity) == (18, None)
    a = analyze(rec.close())
    # the trace shows the Wi-Fi task's CPU: the beacons (no client is connected)
    assert a.task("wifi")["cpu_ns"] == st.beacons * COSTS["wifi_beacon"].ns()
    assert a.task("wifi")["activations"] == st.beacons + 1  # its start, then each beacon


def test_esp_ipc_call_runs_on_the_other_core_ahead_of_everything() -> None:
    k = Kernel(seed=0)
    ran: list = []

    def hog(_arg) -> None:
        current_kernel().cpu_ns(50 * MS)  # core 1 busy: the IPC task preempts it
        while True:
            vTaskDelay(1000)

    def fn(arg) -> None:
        kk = current_kernel()
        ran.append((arg, kk.current_task.name, kk.current_task.core, kk.now_ns))

    def app_main() -> None:
        xTaskCreatePinnedToCore(hog, "hog", 4096, None, 5, None, 1)
        vTaskDelay(5)
        assert esp_ipc_call(1, fn, "x") == 0
        ran.append(("back", current_kernel().now_ns))
    k.run(app_main, until_ms=100)
    assert k.failed is None, k.failed
    assert ran[0][:3] == ("x", "ipc1", 1)
    assert ran[0][3] < 10 * MS  # not after the hog's 50 ms
    assert {t.name for t in k.tasks} >= {"ipc0", "ipc1"}
    assert system_tasks(k).ipc[1]["calls"] == 1
    with pytest.raises(Exception, match="cpu_id"):
        k2 = Kernel()
        k2.run(lambda: esp_ipc_call(2, fn, None), until_ms=10)
        if k2.failed is not None:
            raise RuntimeError(k2.failed.message)


def test_segments_of_a_websocket_frame() -> None:
    assert ws_segments(10, masked=False) == [12]
    assert ws_segments(10, masked=True) == [16]
    assert ws_segments(200, masked=False) == [204]
    assert ws_segments(3000, masked=True) == [1436, 1436, 3000 + 8 - 2872]


def test_socket_traffic_outside_the_websocket_costs_the_same_per_segment() -> None:
    # port 81's httpd writes a 5000-byte JPEG: 4 segments through tcpip and wifi
    k = Kernel(seed=0)
    _server(k, [])
    _run(k, 10)
    st = system_tasks(k)
    before = st.tcpip.stats.cpu_ns
    socket_traffic(k, sent=5000)
    _run(k, 20)
    assert st.tcpip.stats.items["tx_segment"] == 4
    acks = 4 * COSTS["tcpip_rx_segment"].ns(TCPIP_HEADER)  # the host's, 1 ms after each
    assert st.tcpip.stats.cpu_ns - before == acks + sum(
        COSTS["tcpip_tx_segment"].ns(n + TCPIP_HEADER) for n in tcp_segments(5000))
    assert tcp_segments(5000) == [1436, 1436, 1436, 692]
    # before Wi-Fi starts there is nothing to charge
    socket_traffic(Kernel(), sent=100)


def test_espnow_frames_cost_the_wifi_task_and_there_are_no_beacons() -> None:
    from emu.espnow_air import EspNowAir, esp_now_init, esp_now_register_recv_cb, esp_now_send
    k = Kernel(seed=0)
    air = k.hw["espnow"] = EspNowAir(k)
    got: list = []

    def app_main() -> None:
        esp_now_init(1)
        esp_now_register_recv_cb(lambda src, data: got.append(data))
        vTaskDelay(100)
        esp_now_send(b"\xff" * 6, b"beacon")
        while True:
            vTaskDelay(1000)
    for i in range(5):
        air.transmit(bytes(20), "02:00:00:00:00:01", at_ms=10 + 10 * i)
    k.run(app_main, until_ms=500)
    assert k.failed is None, k.failed
    st = system_tasks(k)
    assert len(got) == 5 and st.beacons == 0 and st.wifi.task.affinity == 0
    assert st.wifi.stats.items == {"espnow_rx_frame": 5, "espnow_tx_frame": 1}
    assert st.wifi.stats.cpu_ns == 5 * COSTS["wifi_rx_frame"].ns(20 + 43) + \
        COSTS["wifi_tx_frame"].ns(6 + 43)


def test_udp_datagrams_cost_tcpip_and_wifi_without_acks() -> None:
    from emu.udp_net import UdpNet, udp_bind
    k = Kernel(seed=0)
    udp = k.hw["udp"] = UdpNet(k)
    _server(k, [])
    app = k._test_app

    def udp_task(_arg) -> None:
        sock = udp_bind(45100)
        for _ in range(3):
            sock.recvfrom(portMAX_DELAY)
            sock.sendto("192.168.4.2", 45102, bytes(20))
        while True:
            vTaskDelay(1000)

    def app_main() -> None:
        xTaskCreatePinnedToCore(udp_task, "udp", 4096, None, 2, None, 1)
        app()
    k._test_app = app_main
    for i in range(3):
        udp.host_send(45100, bytes(8), at_ms=50 + 10 * i)
    _run(k, 200)
    st = system_tasks(k)
    assert st.tcpip.stats.items["rx_datagram"] == 3 and st.tcpip.stats.items["tx_datagram"] == 3
    assert st.tcpip.stats.cpu_ns == 3 * (COSTS["tcpip_rx_segment"].ns(8 + 28)
                                         + COSTS["tcpip_tx_segment"].ns(20 + 28))
    assert len(udp.outbox) == 3


def test_a_burst_waits_in_tcpip_instead_of_overflowing_async_tcps_queue() -> None:
    k = Kernel(seed=0)
    seen: list = []
    net = NetEndpoint(k)
    k.hw["net"] = net

    def handler(kind: str, client: int, data) -> None:
        current_kernel().cpu_ns(200_000)  # slower than tcpip delivers
        seen.append(kind)

    def app_main() -> None:
        net.start_server(handler)
        while True:
            vTaskDelay(1000)
    net.connect(1, at_ms=5)
    for _ in range(150):
        net.inject(b"z" * 10, 1, at_ms=10)  # 150 frames at one instant: over the queue's 64
    k.run(app_main, until_ms=200)
    assert k.failed is None, k.failed
    assert seen.count("data") == 150 and net.dropped == 0

"""VL53L5CX: register model (dev-vl53l5cx.md) and the ULD/SparkFun/LidarLib stack on Wire."""

from __future__ import annotations

import struct
from typing import Any

import pytest

from devices import faults as F
from devices import vl53l5cx as V
from devices.i2c_bus import DEFAULT_OVERHEAD_NS
from devices.vl53l5cx import VL53L5CX, Vl53Errors, swap4
from emu.arduino import Wire
from emu.freertos import vTaskDelay, xSemaphoreCreateMutex, xTaskCreatePinnedToCore
from emu.kernel import current_kernel
from services.drivers import vl53l5cx_uld as uld
from services.drivers.bus_lock import BusLock
from services.drivers.lidar_lib import LidarLib
from tests.devices.helpers import FakeKernel, TofWorld, make_bus, run

MS = 1_000_000
DIST = [100 + 25 * z for z in range(64)]


def chip(**kw: Any) -> tuple[VL53L5CX, FakeKernel]:
    d = VL53L5CX(kw.pop("world", TofWorld([float(x) for x in DIST])),
                 errors=kw.pop("errors", Vl53Errors.ideal()), **kw)
    k = FakeKernel()
    d.attach(k)
    return d, k


def wr(d: VL53L5CX, idx: int, data: bytes, t: int) -> None:
    d.i2c_write(0x29, bytes([idx >> 8, idx & 0xFF]) + data, t)


def rd(d: VL53L5CX, idx: int, n: int, t: int) -> bytes:
    d.i2c_write(0x29, bytes([idx >> 8, idx & 0xFF]), t)
    return d.i2c_read(0x29, n, t)


def dci_write(d: VL53L5CX, idx: int, host: bytes, t: int) -> bytes:
    n = len(host)
    msg = V.block_header(idx, n, 0) + swap4(host) + b"\x00\x00\x00\x0f\x05\x01" + \
        struct.pack(">H", n + 8)
    wr(d, 0x3000 - len(msg), msg, t)
    return rd(d, 0x2C00, 4, t + MS)


def dci_read(d: VL53L5CX, idx: int, n: int, t: int) -> bytes:
    wr(d, 0x2FF4, V.block_header(idx, n, 0) + b"\x00\x00\x00\x0f\x00\x02\x00\x08", t)
    assert rd(d, 0x2C00, 4, t + MS) == V.CMD_DONE
    return swap4(rd(d, 0x2C04, n + 12, t + MS))[4:4 + n]


# ---- register model ---------------------------------------------------------------------------

def test_ids_page_register_and_pointer() -> None:
    d, _ = chip()
    wr(d, 0x7FFF, b"\x00", 0)
    assert rd(d, 0x0000, 2, 0) == bytes([0xF0, 0x02])
    assert d.i2c_read(0x29, 1, 0) == b"\x00"             # pointer continued to 0x0002
    assert rd(d, 0x7FFF, 1, 0) == b"\x00"
    wr(d, 0x7FFF, b"\x02", 0)
    assert d.page == 2


def test_boot_state_machine_and_incomplete_image_keeps_rom() -> None:
    d, _ = chip()
    wr(d, 0x7FFF, b"\x00", 0)
    wr(d, 0x000A, b"\x03", 0)
    assert rd(d, 0x0006, 1, MS) == b"\x00"
    wr(d, 0x000A, b"\x01", MS)
    assert rd(d, 0x0006, 1, 2 * MS) == b"\x00"
    assert rd(d, 0x0006, 1, 5 * MS) == b"\x01"           # ROM booted
    wr(d, 0x7FFF, b"\x09", 5 * MS)
    wr(d, 0x0000, bytes(30), 5 * MS)
    wr(d, 0x0040, bytes(30), 5 * MS)                     # a gap: recorded
    wr(d, 0x7FFF, b"\x00", 5 * MS)
    wr(d, 0x000B, b"\x00", 5 * MS)
    wr(d, 0x000B, b"\x01", 5 * MS)
    assert rd(d, 0x0006, 1, 100 * MS) == b"\x01"          # the host would poll for ever
    assert d.image_errors and not d.image_complete


def test_dci_store_and_frequency_range_check() -> None:
    d, _ = chip()
    wr(d, 0x7FFF, b"\x02", 0)
    assert dci_read(d, V.DCI_ZONE_CONFIG, 8, 0) == bytes([4, 4, 4, 0, 8, 8, 0, 0])
    assert dci_write(d, V.DCI_ZONE_CONFIG, bytes([8, 8, 4, 0, 4, 4, 0, 0]), MS) == V.CMD_DONE
    assert d.resolution == 64
    assert dci_write(d, V.DCI_FREQ_HZ, bytes([0, 15, 0, 0]), 2 * MS) == V.CMD_DONE
    st = dci_write(d, V.DCI_FREQ_HZ, bytes([0, 30, 0, 0]), 3 * MS)
    assert st == bytes([0x02, 0x03, 0x7F, 0x00]) and d.frequency_hz == 15
    d2, _ = chip(freq_mode="lenient")
    wr(d2, 0x7FFF, b"\x02", 0)
    dci_write(d2, V.DCI_ZONE_CONFIG, bytes([8, 8, 4, 0, 4, 4, 0, 0]), MS)
    assert dci_write(d2, V.DCI_FREQ_HZ, bytes([0, 30, 0, 0]), 2 * MS) == V.CMD_DONE
    assert d2.frequency_hz == 30 and d2.max_frequency() == 15


def start(d: VL53L5CX, t: int, hz: int = 15) -> None:
    wr(d, 0x7FFF, b"\x02", t)
    dci_write(d, V.DCI_ZONE_CONFIG, bytes([8, 8, 4, 0, 4, 4, 0, 0]), t)
    dci_write(d, V.DCI_FREQ_HZ, bytes([0, hz, 0, 0]), t)
    dci_write(d, V.DCI_OUTPUT_CONFIG, struct.pack("<II", 1440, 13), t)
    wr(d, 0x2FFC, V.START_CMD, t)
    assert rd(d, 0x2C00, 4, t + MS) == V.CMD_DONE and d.ranging


def test_results_block_layout_byte_for_byte() -> None:
    d, k = chip()
    start(d, 0)
    assert rd(d, 0x0000, 4, 60 * MS) == b"\xff\x00\x00\x00"   # no frame yet
    k.advance(67 * MS)                                        # frame 1 at 66.67 ms
    blk = rd(d, 0x0000, 1440, 70 * MS)
    assert len(blk) == 1440 and blk[0:4] == bytes([0, 0x05, 0x05, 0x10])
    assert blk[4:16] == bytes(12) and blk[1432:] == bytes(8)
    headers = {16: "54b400c0", 32: "54c00040", 40: "54d00404", 300: "55d00404",
               560: "cf7c0401", 628: "cfbc0404", 888: "d2bc0402", 1020: "d33c0402",
               1152: "d43c0401", 1220: "d47c0401", 1288: "cc5008c0"}
    for off, h in headers.items():
        assert blk[off:off + 4].hex() == h, off
    host = swap4(blk)
    dist = struct.unpack_from("<64h", host, 1024)
    assert list(dist) == [4 * x for x in DIST]
    # zones 2w, 2w+1 in word w: [hi(v1), lo(v1), hi(v0), lo(v0)]
    v0, v1 = 4 * DIST[0], 4 * DIST[1]
    assert blk[1024:1028] == bytes([v1 >> 8, v1 & 0xFF, v0 >> 8, v0 & 0xFF])
    assert list(host[564:628]) == [1] * 64                   # targets detected
    assert list(host[1224:1288]) == [5] * 64                 # status


def test_stream_count_period_and_snapshot() -> None:
    d, k = chip()
    start(d, 0)
    counts = []
    for n in range(1, 260):
        t = n * round(1e9 / 15) + 10_000
        k.advance(t)
        counts.append(rd(d, 0x0000, 4, t)[0])
    assert counts[:3] == [0, 1, 2] and counts[254] == 254 and counts[255] == 0
    assert 255 not in counts
    assert d.frames_produced == 259
    # a read that starts at 0 is a snapshot: the rest of the block comes from it
    t = 300 * round(1e9 / 15) - 1000
    k.advance(t)
    first = rd(d, 0x0000, 32, t)
    k.advance(t + 5 * MS)
    rest = d.i2c_read(0x29, 32, t + 5 * MS)
    assert first == d._snap[0:32]
    assert rest == d._snap[32:64]


def test_world_noise_path_and_status9() -> None:
    class Reading:
        def __init__(self) -> None:
            import numpy as np
            self.dist_mm = np.array([1000.0] * 64)
            self.valid = np.array([True] * 63 + [False])
            self.sigma_mm = np.array([25.0] * 64)
            self.edge = np.array([True] + [False] * 63)

    class World:
        def advance_to(self, t: int) -> None:
            pass

        def tof_reading(self) -> Reading:
            return Reading()

    d = VL53L5CX(World())
    d.attach(FakeKernel())
    start(d, 0)
    host = swap4(rd(d, 0x0000, 1440, 70 * MS))
    assert struct.unpack_from("<h", host, 1024)[0] == 4000
    status = list(host[1224:1288])
    assert status[0] == 9 and status[1] == 5 and status[63] == 0
    assert host[564 + 63] == 0


# ---- the driver stack on Wire ---------------------------------------------------------------

SPEC_PHASES = {   # dev-vl53l5cx.md section 13: transactions, wire bytes, polls
    "probe": (8, 20, 0),
    "reboot": (49, 187, 2),
    "download": (2873, 94_639, 0),
    "boot": (127, 3_173, 8),
    "lidarlib": (76, 1_698, 9),
    "start": (29, 288, 7),
}


def bring_up(monkeypatch: pytest.MonkeyPatch, bus: Any, until_ms: float = 4000,
             frames: int = 0) -> dict[str, Any]:
    marks: dict[str, int] = {}
    polls: list[int] = []
    real_init, real_wait, real_get = uld.vl53l5cx_init, uld.WaitMs, uld.vl53l5cx_get_ranging_data
    reads: list[tuple[int, int]] = []

    def init(p_dev: Any) -> int:
        marks.setdefault("init0", current_kernel().now_ns)
        rc = real_init(p_dev)
        marks["init1"] = current_kernel().now_ns
        return rc

    def wait(p: Any, ms: int) -> int:
        if ms == 10:
            polls.append(current_kernel().now_ns)
        return real_wait(p, ms)

    def get(p_dev: Any, res: Any) -> int:
        t0 = current_kernel().now_ns
        rc = real_get(p_dev, res)
        reads.append((t0, current_kernel().now_ns))
        return rc

    monkeypatch.setattr(uld, "vl53l5cx_init", init)
    monkeypatch.setattr(uld, "WaitMs", wait)
    monkeypatch.setattr(uld, "vl53l5cx_get_ranging_data", get)
    out: dict[str, Any] = {"marks": marks, "polls": polls, "grids": [], "reads": reads}

    def app() -> None:
        k = current_kernel()
        lib = LidarLib()
        marks["t0"] = k.now_ns
        out["ok"] = lib.begin(Wire)
        marks["begun"] = k.now_ns
        lib.set_row(1)
        lib.set_ranging_frequency(30)
        lib.start()
        marks["started"] = k.now_ns
        g = [0] * 64
        for _ in range(frames):
            t1 = k.now_ns
            ok = lib.get_grid(g, 50)
            out["grids"].append((ok, k.now_ns - t1, list(g)))
            vTaskDelay(1)
        out["lib"] = lib

    out["k"] = run(bus, app, until_ms)
    return out


def phase_stats(bus: Any, out: dict[str, Any]) -> dict[str, tuple[int, int, int]]:
    m = out["marks"]
    log = [r for r in bus.log if r.addr == 0x29]
    dl0 = next(i for i, r in enumerate(log) if r.rw == "w" and r.data == b"\x7f\xff\x09")
    dl1 = next(i for i, r in enumerate(log) if i > dl0 and r.data == b"\x7f\xff\x01")
    t_dl0, t_dl1 = log[dl0].t_ns, log[dl1].t_ns + 1
    bounds = {"probe": (m["t0"], m["init0"]), "reboot": (m["init0"], t_dl0),
              "download": (t_dl0, t_dl1), "boot": (t_dl1, m["init1"]),
              "lidarlib": (m["init1"], m["begun"]), "start": (m["begun"], m["started"])}
    stats = {}
    for name, (a, b) in bounds.items():
        segs = [r for r in log if a <= r.t_ns < b]
        polls = [t for t in out["polls"] if a <= t < b]
        stats[name] = (len(segs), sum(len(r.data) + 1 for r in segs), len(polls))
    return stats


def test_bring_up_traffic_timing_and_frames(monkeypatch: pytest.MonkeyPatch) -> None:
    dev = VL53L5CX(TofWorld([float(x) for x in DIST], [True] * 63 + [False]),
                   errors=Vl53Errors.ideal())
    bus = make_bus(dev)
    out = bring_up(monkeypatch, bus, until_ms=4500, frames=6)
    assert out["ok"] is True
    assert phase_stats(bus, out) == SPEC_PHASES
    m = out["marks"]
    total_s = (m["started"] - m["t0"]) / 1e9
    assert total_s == pytest.approx(3.05, rel=0.10)               # spec: ~2.9-3.2 s
    wire_s = sum(r.dur_ns for r in bus.log if m["t0"] <= r.t_ns < m["started"]) / 1e9
    assert wire_s == pytest.approx(2.27, rel=0.10)                # spec: ~2.27 s of wire time
    assert dev.image_complete and dev.resolution == 64 and dev.frequency_hz == 15
    assert "[LidarLib] setRangingFrequency(30) rejected by sensor" in out["k"].log
    assert dev.offset_matches_nvm is True
    # frames: 64 distances, invalid zone -> 0; per-frame time near the spec's 36-41 ms
    oks = [g for g in out["grids"] if g[0]]
    assert len(oks) >= 4
    assert oks[-1][2] == DIST[:63] + [0]
    for a, b in out["reads"]:
        assert (b - a) / 1e6 == pytest.approx(38.5, rel=0.10)     # spec: 36-41 ms per frame
        wire = sum(r.dur_ns for r in bus.log if a <= r.t_ns < b) / 1e6
        assert wire == pytest.approx(33.7, rel=0.10)              # spec: ~33.7 ms of wire
    assert out["lib"].hz() == 30


def test_results_read_blocks_for_computed_bus_time() -> None:
    dev = VL53L5CX(TofWorld([float(x) for x in DIST]), errors=Vl53Errors.ideal())
    bus = make_bus(dev)
    out: dict[str, int] = {}

    def app() -> None:
        from services.drivers.sparkfun_vl53l5cx import SparkFun_VL53L5CX
        k = current_kernel()
        s = SparkFun_VL53L5CX()
        assert s.begin(0x29, Wire) and s.set_resolution(64)
        assert s.set_ranging_frequency(15)
        s.start_ranging()
        vTaskDelay(80)
        res = uld.VL53L5CX_ResultsData()
        t0 = k.now_ns
        s.get_ranging_data(res)
        out["dt"] = k.now_ns - t0
        out["d0"] = res.distance_mm[0]

    run(bus, app, 5000)
    # index write + Sr + 32 bytes, then 44 x 32-byte reads; one driver overhead per transaction
    bits = (1 + 27 + 1 + 9 * 33 + 1) + 44 * (1 + 9 * 33 + 1)
    assert out["dt"] == 45 * DEFAULT_OVERHEAD_NS + bits * 2_500
    assert out["d0"] == DIST[0]


def test_download_nack_makes_lidarlib_retry(monkeypatch: pytest.MonkeyPatch) -> None:
    dev = VL53L5CX(TofWorld([float(x) for x in DIST]), errors=Vl53Errors.ideal())
    bus = make_bus(dev)
    bus.add_fault(F.data_nack(0x29, byte_index=10, nth=1000))
    out = bring_up(monkeypatch, bus, until_ms=8000)
    assert out["ok"] is True
    downloads = [r for r in bus.log if r.addr == 0x29 and r.data == b"\x7f\xff\x09"]
    assert len(downloads) == 2 and dev.image_complete


def test_nack_on_rom_release_hangs_the_uld_holding_the_mutex() -> None:
    clean = make_bus(VL53L5CX(TofWorld([float(x) for x in DIST]), errors=Vl53Errors.ideal()))
    clean.add_fault(F.addr_nack(0x29, at_ns=10**15))     # never fires; same counting
    state: dict[str, Any] = {}

    def app_once() -> None:
        from services.drivers.sparkfun_vl53l5cx import SparkFun_VL53L5CX
        SparkFun_VL53L5CX().begin(0x29, Wire)

    run(clean, app_once, 4000)
    writes = [r for r in clean.log if r.addr == 0x29 and r.rw == "w"]
    nth = 1 + next(i for i, r in enumerate(writes) if r.data == b"\x00\x0a\x01")

    bus = make_bus(VL53L5CX(TofWorld([float(x) for x in DIST]), errors=Vl53Errors.ideal()))
    bus.add_fault(F.addr_nack(0x29, rw="w", nth=nth))

    def other(lock: BusLock) -> None:
        vTaskDelay(500)
        state["other_got_lock"] = lock.lock(5000)           # like BMI270Driver.begin's lock
        state["other_t"] = current_kernel().now_ns
        while True:
            vTaskDelay(1000)

    def app() -> None:
        from services.drivers.sparkfun_vl53l5cx import SparkFun_VL53L5CX
        lock = BusLock(xSemaphoreCreateMutex())
        xTaskCreatePinnedToCore(other, "odom", 4096, lock, 3, None, 1)
        lock.lock(200)
        state["begin"] = SparkFun_VL53L5CX().begin(0x29, Wire)    # never returns
        lock.unlock()

    k = run(bus, app, 7000)
    assert "begin" not in state
    assert state["other_got_lock"] is False and state["other_t"] == pytest.approx(5.5e9, rel=0.01)
    polls = [r.t_ns for r in bus.log if r.data == b"\x00\x06"]
    assert len(polls) > 600                                        # 10 ms polls for ~6.9 s
    assert polls[-1] > 6.9e9 and not k.ended


def test_frozen_stream_count_looks_like_no_data(monkeypatch: pytest.MonkeyPatch) -> None:
    dev = VL53L5CX(TofWorld([float(x) for x in DIST]), errors=Vl53Errors.ideal(),
                   freeze_stream=True)
    out = bring_up(monkeypatch, make_bus(dev), until_ms=4000, frames=8)
    oks = [g[0] for g in out["grids"]]
    assert oks.count(True) == 1 and dev.frames_produced >= 5        # only the first is new


def test_stop_ranging_sequence() -> None:
    dev = VL53L5CX(TofWorld([float(x) for x in DIST]), errors=Vl53Errors.ideal())
    bus = make_bus(dev)
    out: dict[str, Any] = {}

    def app() -> None:
        from services.drivers.sparkfun_vl53l5cx import SparkFun_VL53L5CX
        s = SparkFun_VL53L5CX()
        assert s.begin(0x29, Wire) and s.set_resolution(64) and s.set_ranging_frequency(15)
        s.start_ranging()
        vTaskDelay(200)
        out["n0"] = len(bus.log)
        out["ok"] = s.stop_ranging()

    run(bus, app, 5000)
    tail = [(r.rw, r.data.hex()) for r in bus.log[out["n0"]:]]
    # RdMulti 0x2FFC (auto-stop flag), P0, 0x0015 <- 16, 0x0014 <- 01, RdByte 0x0006 until bit 7,
    # then 0x0014 <- 00, 0x0015 <- 00, 0x0009 <- 04, P2
    assert tail[:5] == [("w", "2ffc"), ("r", "00030000"), ("w", "7fff00"), ("w", "001516"),
                        ("w", "001401")]
    polls = [i for i, t in enumerate(tail) if t == ("w", "0006")]
    assert len(polls) >= 1 and tail[polls[-1] + 1][1] == "80"
    assert tail[-4:] == [("w", "001400"), ("w", "001500"), ("w", "000904"), ("w", "7fff02")]
    assert out["ok"] is True and not dev.ranging

"""BMI270: register model (dev-bmi270.md) and the SparkFun/Bosch/BMI270Driver stack on Wire."""

from __future__ import annotations

import hashlib
import statistics
import struct

import pytest

from devices import bmi270 as B
from devices import faults as F
from devices.bmi270 import BMI270, Bmi270Errors
from devices.i2c_bus import DEFAULT_OVERHEAD_NS
from emu.arduino import Wire
from emu.freertos import vTaskDelay, xSemaphoreCreateMutex, xTaskDelayUntil
from emu.kernel import current_kernel
from services.drivers import bmi270_api as api
from services.drivers.bmi270_driver import BMI270Driver
from services.drivers.bus_lock import BusLock
from services.drivers.sparkfun_bmi270 import BMI270 as SparkFunBMI270
from tests.devices.helpers import FakeKernel, ImuWorld, make_bus, run

MS = 1_000_000


def chip(rate_dps: float = 0.0, **kw: object) -> tuple[BMI270, FakeKernel, ImuWorld]:
    w = ImuWorld(rate_dps)
    d = BMI270(w, errors=kw.pop("errors", Bmi270Errors.ideal()), **kw)  # type: ignore[arg-type]
    k = FakeKernel()
    d.attach(k)
    return d, k, w


def rd(d: BMI270, reg: int, n: int, t: int) -> bytes:
    d.i2c_write(0x68, bytes([reg]), t)
    return d.i2c_read(0x68, n, t)


def wr(d: BMI270, reg: int, data: bytes, t: int) -> None:
    d.i2c_write(0x68, bytes([reg]) + data, t)


# ---- register model ---------------------------------------------------------------------------

def test_reset_values_and_pointer_kept_across_stop() -> None:
    d, _, _ = chip()
    t = MS
    assert rd(d, 0x00, 1, t) == b"\x24"
    assert rd(d, 0x40, 4, t) == bytes([0xA8, 0x02, 0xA9, 0x00])
    assert rd(d, 0x7C, 3, t) == bytes([0x03, 0x00, 0x00])
    assert d.i2c_read(0x68, 2, t) == bytes([0x03, 0x00])       # same start register again
    assert rd(d, 0x03, 1, t) == b"\x10"                         # STATUS: cmd_rdy


def test_not_acknowledged_during_450us_after_reset() -> None:
    d, _, _ = chip()
    assert not d.i2c_present(0x68, 400_000)
    assert d.i2c_present(0x68, 450_000)
    wr(d, 0x7E, b"\xb6", 10 * MS)
    assert not d.i2c_present(0x68, 10 * MS + 449_000)


def test_soft_reset_restores_registers_and_clears_config() -> None:
    d, _, _ = chip()
    t = MS
    wr(d, 0x7C, b"\x00", t)
    wr(d, 0x41, b"\x01", t + MS)
    wr(d, 0x7E, b"\xb6", t + 2 * MS)
    assert rd(d, 0x41, 1, t + 3 * MS) == b"\x02"
    assert rd(d, 0x7C, 1, t + 3 * MS) == b"\x03"
    assert rd(d, 0x7E, 1, t + 3 * MS) == b"\x00"               # CMD reads 0


def test_aps_write_spacing_is_enforced() -> None:
    d, _, _ = chip()
    t = MS
    wr(d, 0x41, b"\x01", t)
    wr(d, 0x41, b"\x00", t + 100_000)                 # too early with APS on: dropped
    assert rd(d, 0x41, 1, t + MS) == b"\x01" and d.aps_violations == 1
    wr(d, 0x7C, b"\x02", t + 2 * MS)                  # APS off
    wr(d, 0x41, b"\x00", t + 2 * MS + 10_000)
    assert rd(d, 0x41, 1, t + 3 * MS) == b"\x00"


def _upload(d: BMI270, image: bytes, t: int, order: list[int] | None = None) -> int:
    wr(d, 0x7C, b"\x02", t)
    wr(d, 0x59, b"\x00", t + MS)
    t += 2 * MS
    for k in order if order is not None else range(len(image) // 32):
        wr(d, 0x5B, bytes([0, k]), t)
        wr(d, 0x5E, image[32 * k:32 * k + 32], t + 10_000)
        t += 20_000
    wr(d, 0x59, b"\x01", t)
    return t


def test_config_upload_accepted_with_right_layout() -> None:
    d, _, _ = chip(init_latency_ns=10 * MS)
    image = api.bmi270_config_file
    t = _upload(d, image, MS)
    assert rd(d, 0x21, 1, t + 9 * MS) == b"\x00"
    assert rd(d, 0x21, 1, t + 10 * MS) == b"\x01"
    assert bytes(d._cfg) == image and not d.config_genuine
    assert rd(d, 0x5E, 1, t + 11 * MS) == bytes([image[-1]])     # INIT_DATA traps the address


@pytest.mark.parametrize("order,why", [
    (list(range(255)), "short"),
    ([1, 0] + list(range(2, 256)), "order"),
])
def test_config_upload_layout_errors(order: list[int], why: str) -> None:
    d, _, _ = chip()
    t = _upload(d, api.bmi270_config_file, MS, order)
    assert rd(d, 0x21, 1, t + 20 * MS)[0] & 0x0F == 0x02
    assert d.config_errors


def test_genuine_image_recognised_by_hash(monkeypatch: pytest.MonkeyPatch) -> None:
    image = bytes(8192)
    monkeypatch.setattr(B, "CONFIG_SHA256", hashlib.sha256(image).hexdigest())
    d, _, _ = chip(strict_config=True)
    t = _upload(d, image, MS)
    assert rd(d, 0x21, 1, t + 20 * MS) == b"\x01" and d.config_genuine
    d2, _, _ = chip(strict_config=True)
    t = _upload(d2, api.bmi270_config_file, MS)
    assert rd(d2, 0x21, 1, t + 20 * MS) == b"\x02"


def test_sampling_startup_scaling_and_sign() -> None:
    d, _, w = chip(100.0)
    t0 = MS
    wr(d, 0x7D, b"\x06", t0)
    burst = rd(d, 0x03, 24, t0 + 40 * MS)
    assert burst[15:21] == bytes(6)                              # gyro not started yet
    b = rd(d, 0x03, 24, t0 + 50 * MS)
    ax, ay, az, gx, gy, gz = struct.unpack_from("<6h", b, 9)
    assert gz == round(-100.0 * 16.384) and gx == 0
    assert az == -4096                                           # inverted chip: -1 g
    assert b[0] & 0x40                                           # drdy_gyr
    b2 = rd(d, 0x03, 24, t0 + 50 * MS + 1000)
    assert not b2[0] & 0x40                                      # cleared by the read
    w.rate_dps = -30.0
    same = rd(d, 0x03, 24, t0 + 50 * MS + 2000)                  # same 5 ms sample: held
    assert struct.unpack_from("<h", same, 19)[0] == gz
    later = rd(d, 0x03, 24, t0 + 56 * MS)
    assert struct.unpack_from("<h", later, 19)[0] == round(30.0 * 16.384)


def test_sensor_time_counter() -> None:
    d, _, _ = chip()
    b = rd(d, 0x18, 3, 390_625_000)              # 10^4 ticks of 39.0625 us
    assert b[0] | b[1] << 8 | b[2] << 16 == 10_000
    b = rd(d, 0x18, 3, 700_000_000_000)          # wraps at 2^24
    assert b[0] | b[1] << 8 | b[2] << 16 == int(700e9 / 39062.5) % (1 << 24)


def test_noise_model_is_seeded_and_datasheet_sized() -> None:
    def samples(seed: int) -> list[int]:
        w = ImuWorld(0.0)
        d = BMI270(w)
        k = FakeKernel(seed)
        d.attach(k)
        wr(d, 0x7D, b"\x06", MS)
        return [struct.unpack_from("<h", rd(d, 0x03, 24, 60 * MS + i * 5 * MS), 19)[0]
                for i in range(400)]

    a = samples(1)
    assert a == samples(1) and a != samples(2)
    dps = [v / 16.384 for v in a]
    assert abs(statistics.mean(dps)) < 0.6                       # zero-rate offset +-0.5
    assert 0.06 < statistics.stdev(dps) < 0.12                   # ~0.09 dps rms


# ---- the driver stack on Wire ---------------------------------------------------------------

APS, NORM = 450, 2


def expected_init() -> list[tuple[str, int, object, int]]:
    """dev-bmi270.md section 4: (op, reg, len or data, delay after in us), rows 1-539."""
    blob = api.bmi270_config_file
    rows: list[tuple[str, int, object, int]] = [
        ("R", 0x00, 1, APS), ("W", 0x7E, b"\xb6", APS + 2000),
        ("R", 0x7C, 1, APS), ("W", 0x7C, b"\x02", APS),
        ("R", 0x59, 1, NORM), ("W", 0x59, b"\x00", NORM)]
    for k in range(256):
        rows += [("W", 0x5B, bytes([0x00, k]), NORM), ("W", 0x5E, blob[32 * k:32 * k + 32], NORM)]
    rows += [
        ("R", 0x59, 1, NORM), ("W", 0x59, b"\x01", NORM),
        ("R", 0x7C, 1, NORM), ("W", 0x7C, b"\x03", NORM + 20000),
        ("R", 0x21, 1, APS),
        ("R", 0x7C, 1, APS), ("W", 0x7C, b"\x02", APS),
        ("W", 0x2F, b"\x00", NORM), ("R", 0x30, 16, NORM),
        ("R", 0x7C, 1, NORM), ("W", 0x7C, b"\x03", NORM),
        ("R", 0x7D, 1, APS), ("W", 0x7D, b"\x06", APS),
        ("R", 0x40, 2, APS), ("R", 0x7C, 1, APS), ("W", 0x7C, b"\x03", APS),
        ("R", 0x42, 2, APS), ("R", 0x7C, 1, APS), ("W", 0x7C, b"\x03", APS),
        ("R", 0x7C, 1, APS), ("W", 0x7C, b"\x03", APS)]
    return rows


def accesses(bus: object) -> list[tuple[str, int, object, int, int]]:
    """Bus segments folded into register accesses: (op, reg, len|data, start_ns, end_ns)."""
    out = []
    log = [r for r in bus.log if r.addr == 0x68]  # type: ignore[attr-defined]
    i = 0
    while i < len(log):
        r = log[i]
        if r.rw == "w" and len(r.data) == 1 and i + 1 < len(log) and log[i + 1].rw == "r":
            n = log[i + 1]
            out.append(("R", r.data[0], len(n.data), r.t_ns, n.t_ns + n.dur_ns))
            i += 2
        else:
            out.append(("W", r.data[0], bytes(r.data[1:]), r.t_ns, r.t_ns + r.dur_ns))
            i += 1
    return out


def test_driver_init_matches_spec_table_and_measures_turn_rate() -> None:
    world = ImuWorld(0.0)
    dev = BMI270(world, errors=Bmi270Errors.ideal())
    bus = make_bus(dev)
    out: dict[str, object] = {}

    def app() -> None:
        k = current_kernel()
        vTaskDelay(500)
        drv = BMI270Driver(lock=BusLock(xSemaphoreCreateMutex()))
        t0 = k.now_ns
        out["begin"] = drv.begin()
        out["t_begin"] = k.now_ns - t0
        drv.set_invert(True)
        world.rate_dps = 90.0
        yaw = [0.0]
        last = [k.now_ns // MS]
        for _ in range(200):                 # 1 s at 90 deg/s
            drv.read_yaw_deg(yaw)
            xTaskDelayUntil(last, 5)
        out["gz"] = drv.gz
        world.rate_dps = 0.0
        for _ in range(40):
            drv.read_yaw_deg(yaw)
            xTaskDelayUntil(last, 5)
        out["yaw"] = yaw[0]

    run(bus, app, 5000)
    assert out["begin"] is True
    acc = accesses(bus)
    exp = expected_init()
    assert len([a for a in acc[:len(exp)] if a[0] == "R"]) == 15
    assert len([a for a in acc[:len(exp) + 1] if a[0] == "W"]) == 525
    for i, (e, a) in enumerate(zip(exp, acc, strict=False)):
        assert (a[0], a[1]) == (e[0], e[1]), f"row {i + 1}: {a[:3]} != {e[:3]}"
        assert a[2] == e[2], f"row {i + 1}: data"
        gap = acc[i + 1][3] - a[4]
        assert gap == e[3] * 1000 + DEFAULT_OVERHEAD_NS, f"row {i + 1}: gap {gap}"
    drv_write = acc[len(exp)]
    assert drv_write[:3] == ("W", 0x7D, b"\x0e")
    hold = acc[len(exp) - 1][4] - acc[0][3]
    assert 0.26e9 <= hold <= 0.32e9                              # spec: ~0.26-0.3 s
    # runtime reads: [W 0x03][R 24] then 450 us
    rt = acc[len(exp) + 1:len(exp) + 3]
    assert [(a[0], a[1], a[2]) for a in rt] == [("R", 0x03, 24)] * 2
    regs = dev.regs.values
    assert (regs[0x7D], regs[0x7C], regs[0x40], regs[0x42]) == (0x0E, 0x03, 0xA8, 0xA9)
    assert dev.internal_status == 0x01
    assert out["gz"] == pytest.approx(round(-90 * 16.384) / 16.384)
    assert out["yaw"] == pytest.approx(90.0, abs=1.0)


def _sparkfun_begin(bus: object, fault: F.Fault | None = None, **dev_kw: object) -> int:
    out: dict[str, int] = {}

    def app() -> None:
        vTaskDelay(5)
        if fault is not None:
            bus.add_fault(fault)  # type: ignore[attr-defined]
        out["rc"] = SparkFunBMI270().begin_i2c(0x68, Wire)

    run(bus, app, 2000)  # type: ignore[arg-type]
    return out["rc"]


def test_init_fault_codes() -> None:
    bus = make_bus(BMI270(ImuWorld(), errors=Bmi270Errors.ideal()))
    assert _sparkfun_begin(bus, F.data_nack(0x68, byte_index=1, nth=100)) == api.BMI2_E_COM_FAIL
    bus = make_bus(BMI270(ImuWorld(), errors=Bmi270Errors.ideal()))
    assert _sparkfun_begin(bus, F.addr_nack(0x68, nth=7, rw="w")) == api.BMI2_E_COM_FAIL
    bus = make_bus(BMI270(ImuWorld(), errors=Bmi270Errors.ideal()))
    assert _sparkfun_begin(bus, F.corrupt(0x68, byte_index=0, xor_mask=0x01, nth=1)) \
        == api.BMI2_E_DEV_NOT_FOUND
    bus = make_bus(BMI270(ImuWorld(), errors=Bmi270Errors.ideal(), init_latency_ns=25 * MS))
    assert _sparkfun_begin(bus) == api.BMI2_E_CONFIG_LOAD
    bus = make_bus(BMI270(ImuWorld(), errors=Bmi270Errors.ideal()))
    assert _sparkfun_begin(bus, F.timeout(0x68, nth=50)) == api.BMI2_E_COM_FAIL


def test_odom_style_retry_after_init_failure() -> None:
    dev = BMI270(ImuWorld(), errors=Bmi270Errors.ideal())
    bus = make_bus(dev)
    bus.add_fault(F.data_nack(0x68, byte_index=1, nth=300))
    out: dict[str, object] = {"tries": 0}

    def app() -> None:
        drv = BMI270Driver(lock=BusLock(xSemaphoreCreateMutex()))
        vTaskDelay(500)
        while True:
            out["tries"] = int(out["tries"]) + 1  # type: ignore[call-overload]
            if drv.begin():
                break
            for _ in range(20):
                vTaskDelay(50)
        out["t"] = current_kernel().now_ns

    run(bus, app, 6000)
    assert out["tries"] == 2 and dev.inits == 1                 # INIT_CTRL=1 once per reset
    assert dev.internal_status == 0x01


def test_runtime_faults_seen_by_the_driver() -> None:
    world = ImuWorld(0.0)
    dev = BMI270(world, errors=Bmi270Errors.ideal())
    bus = make_bus(dev)
    out: dict[str, object] = {}

    def app() -> None:
        vTaskDelay(500)
        drv = BMI270Driver()
        drv.begin()
        drv.set_invert(True)
        world.rate_dps = 10.0
        yaw = [123.0]
        vTaskDelay(10)
        drv.read_yaw_deg(yaw)
        vTaskDelay(5)
        # read phase NACK: not detected, stale buffer parsed as a valid sample
        bus.add_fault(F.addr_nack(0x68, rw="r"))
        world.rate_dps = 300.0
        out["stale_ok"] = drv.read_sensor()
        out["stale_gz"] = drv.gz
        # pointer-write NACK: sample dropped
        bus.add_fault(F.addr_nack(0x68, rw="w"))
        out["dropped"] = drv.read_sensor()
        vTaskDelay(5)
        # a corrupted MSB of gz: the 50 dps spike gate returns true without writing the output
        world.rate_dps = 10.0
        drv.read_yaw_deg(yaw)
        vTaskDelay(5)
        bus.add_fault(F.corrupt(0x68, byte_index=20, xor_mask=0x40))
        before = yaw[0] = -1.0
        out["spike_ret"] = drv.read_yaw_deg(yaw)
        out["spike_untouched"] = yaw[0] == before
        # power loss: NACK while off, back in POR state: reads succeed but stay 0
        bus.add_fault(F.power_loss(0x68, duration_ns=20 * MS, nth=1))
        vTaskDelay(5)
        out["off"] = drv.read_sensor()
        vTaskDelay(40)
        out["after"] = (drv.read_sensor(), drv.gz)
        out["sleep"] = drv.sleep()

    run(bus, app, 4000)
    assert out["stale_ok"] is True and out["stale_gz"] == pytest.approx(-10.0, abs=0.1)
    assert out["dropped"] is False
    assert out["spike_ret"] is True and out["spike_untouched"] is True
    assert out["off"] is False
    assert out["after"] == (True, 0.0)
    assert out["sleep"] is True and dev.regs.values[0x7C] == 0x02 and dev.regs.values[0x7D] == 0


def test_same_seed_same_traffic_and_samples() -> None:
    def once(seed: int) -> list[tuple[int, str, bytes]]:
        dev = BMI270(ImuWorld(5.0))
        bus = make_bus(dev)

        def app() -> None:
            vTaskDelay(500)
            drv = BMI270Driver()
            drv.imu.begin_i2c(0x68, Wire)
            vTaskDelay(60)
            for _ in range(50):
                drv.read_sensor()
                vTaskDelay(5)

        run(bus, app, 1500, seed=seed)
        return [(r.t_ns, r.rw, r.data) for r in bus.log]

    a = once(3)
    assert a == once(3) and a != once(4)

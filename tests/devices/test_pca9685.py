"""PCA9685 + TB6612: register model (dev-pca9685.md) and PWMServoDriver/MotionLib on Wire."""

from __future__ import annotations

import pytest

from devices import faults as F
from devices.i2c_bus import DEFAULT_OVERHEAD_NS, NACK_DATA, OK
from devices.pca9685 import PCA9685
from devices.tb6612 import TB6612
from emu.arduino import Wire
from emu.kernel import current_kernel
from services.drivers.motion_lib import MotionConfig, MotionLib
from services.drivers.pwm_servo_driver import Adafruit_PWMServoDriver
from tests.devices.helpers import FakeKernel, MotorWorld, make_bus, run

MS = 1_000_000


def chip() -> tuple[PCA9685, TB6612, MotorWorld]:
    p = PCA9685()
    p.attach(FakeKernel())
    w = MotorWorld()
    return p, TB6612(p, w), w


def wr(p: PCA9685, data: bytes, t: int = MS, addr: int = 0x40) -> int:
    return p.i2c_write(addr, data, t)


def rd(p: PCA9685, reg: int, n: int = 1, t: int = MS) -> bytes:
    p.i2c_write(0x40, bytes([reg]), t)
    return p.i2c_read(0x40, n, t)


def led(ch: int, on: int, off: int) -> bytes:
    return bytes([6 + 4 * ch, on & 0xFF, on >> 8, off & 0xFF, off >> 8])


# ---- register model ---------------------------------------------------------------------------

def test_power_on_values_and_allcall() -> None:
    p, _, _ = chip()
    assert rd(p, 0x00, 2) == bytes([0x11, 0x11])       # AI = 0 at POR: the same register
    assert rd(p, 0x01) == b"\x04"
    assert rd(p, 0x09) == b"\x10" and rd(p, 0xFE) == b"\x1e"
    assert p.i2c_present(0x70, 0)
    wr(p, b"\x00\x20")
    assert not p.i2c_present(0x70, 0) and p.i2c_present(0x40, 0)


def test_auto_increment_and_wrap_rules() -> None:
    p, _, _ = chip()
    wr(p, b"\x00\x21")                                  # awake, AI = 1, ALLCALL
    wr(p, bytes([0x44, 0xAA, 0xBB, 0xCC]))              # 0x44, 0x45, then wraps to MODE1
    assert p.regs.values[0x44] == 0xAA and p.regs.values[0x45] == 0x1B    # bits 7:5 read-only
    assert p.mode1 == 0x4C & 0x7F                        # 0xCC with RESTART not stored
    wr(p, b"\x00\x10")                                   # sleep, AI off
    wr(p, bytes([0xFE, 0x05, 0x07]))                    # AI = 0: both bytes to PRE_SCALE
    assert p.prescale == 0x07 and p.regs.values[0x00] == 0x10
    wr(p, b"\x00\x30")
    wr(p, bytes([0xFD, 0x10, 0x22]))                    # ALL_LED_OFF_H, then 0xFE
    assert p.prescale == 0x22 and all(p.counts(ch)[3] for ch in range(16))


def test_reserved_register_nacked_on_the_bus() -> None:
    p = PCA9685()
    bus = make_bus(p)
    assert bus.transfer(0x40, b"\x50\x00", 0, now_ns=MS)[0] == NACK_DATA
    assert bus.transfer(0x40, b"\xfa\x00", 0, now_ns=2 * MS)[0] == OK


def test_prescale_only_in_sleep() -> None:
    p, _, _ = chip()
    wr(p, b"\xfe\x05")
    assert p.prescale == 0x05                           # asleep at POR
    wr(p, b"\x00\x00")
    wr(p, b"\xfe\x79")
    assert p.prescale == 0x05
    assert p.pwm_hz == pytest.approx(25e6 / 24576)


def test_restart_flag_and_oscillator_start() -> None:
    p, _, _ = chip()
    wr(p, b"\x00\x20", MS)                              # awake, AI
    wr(p, led(3, 0, 1000), MS)
    assert p.channel(3)[0] == pytest.approx(1000 / 4096)
    wr(p, b"\x00\x30", 2 * MS)                          # sleep while PWM runs
    assert p.mode1 & 0x80 and p.channel(3)[0] == 0.0
    wr(p, b"\x00\x20", 3 * MS)                          # wake: still halted
    assert p.channel(3)[0] == 0.0
    wr(p, b"\x00\xa0", 3 * MS + 100_000)                # RESTART before 500 us: ignored
    assert p.mode1 & 0x80 and p.restart_violations == 1
    wr(p, b"\x00\xa0", 4 * MS)
    assert p.mode1 == 0x20 and p.channel(3)[0] == pytest.approx(1000 / 4096)


def test_full_on_off_precedence_and_tb6612_truth_table() -> None:
    p, tb, w = chip()
    wr(p, b"\x00\x20")
    wr(p, led(7, 4096, 4096))                           # full ON and full OFF: OFF wins
    assert p.channel(7) == (0.0, 0)
    wr(p, led(7, 0, 2048))
    wr(p, led(5, 4096, 0))                              # BR IN1 high
    wr(p, led(6, 0, 4096))                              # BR IN2 low
    assert tb.modes[0] == "cw" and w.duties[0] == 0.5
    wr(p, led(5, 0, 4096))
    wr(p, led(6, 4096, 0))
    assert tb.modes[0] == "ccw" and w.duties[0] == -0.5
    wr(p, led(5, 4096, 0))
    assert tb.modes[0] == "brake" and w.duties[0] == 0.0
    wr(p, led(5, 0, 4096))
    wr(p, led(6, 0, 4096))
    assert tb.modes[0] == "stop" and w.duties[0] == 0.0


# ---- the driver stack on Wire ---------------------------------------------------------------

def expected_begin() -> list[bytes]:
    """dev-pca9685.md section 3 rows 1-26 as the bytes after the address of each segment."""
    rows = [b"", b"\x00\x80", b"\x00", b"\x00", b"\x00\x10", b"\xfe\x05", b"\x00\x00",
            b"\x00\xa0", b"\x00", b"\x20", b"\x00\x30", b"\xfe\x05", b"\x00\x20", b"\x00\xa0",
            b"\x01", b"\x04", b"\x01\x04"]
    for ch in (5, 6, 7, 4, 2, 1, 12, 9, 8, 13, 14, 15):
        rows.append(led(ch, 0, 4096))
    return rows


def test_motionlib_begin_sequence_and_drive_duties() -> None:
    pca = PCA9685()
    world = MotorWorld()
    tb = TB6612(pca, world)
    bus = make_bus(pca)
    out: dict[str, object] = {}

    def app() -> None:
        k = current_kernel()
        m = MotionLib(MotionConfig(pwmFreqHz=950, maxDuty01=1.0))
        t0 = k.now_ns
        out["begin"] = m.begin()
        out["t_begin"] = k.now_ns - t0
        out["state"] = (pca.mode1, pca.regs.values[0x01], pca.prescale)
        n0 = len(bus.log)
        t0 = k.now_ns
        m.drive(0.6, 0.0, 0.0)
        out["t_drive"] = k.now_ns - t0
        out["drive_segs"] = bus.log[n0:]
        out["fwd"] = world.duties
        m.drive(0.0, 0.3, 0.15)
        out["mix"] = world.duties
        m.motors_stop_all()
        out["stop"] = (world.duties, tb.modes)

    run(bus, app, 200)
    segs = [r.data for r in bus.log if r.addr == 0x40]
    assert segs[:len(expected_begin())] == expected_begin()
    assert out["begin"] is True and out["state"] == (0x20, 0x04, 5)
    assert 20 * MS <= out["t_begin"] <= 30 * MS                 # ~20 ms of delays + 26 txns
    n = round(4095 * 0.6)
    assert [r.data for r in out["drive_segs"]] == [   # type: ignore[attr-defined]
        led(5, 4096, 0), led(6, 0, 4096), led(7, 0, n),
        led(4, 0, 4096), led(2, 4096, 0), led(1, 0, n),
        led(12, 4096, 0), led(9, 0, 4096), led(8, 0, n),
        led(13, 0, 4096), led(14, 4096, 0), led(15, 0, n)]
    wire = sum(r.dur_ns for r in out["drive_segs"])  # type: ignore[attr-defined]
    assert wire == pytest.approx(1.7 * MS, rel=0.10)            # spec: ~1.7 ms of wire time
    assert out["t_drive"] == wire + 12 * DEFAULT_OVERHEAD_NS
    d = n / 4096
    assert out["fwd"] == pytest.approx((d, -d, d, -d))
    # T = 0.3, R = 0.15: BR = .45, FR = .15, BL = -.45, FL = -.15
    q = [round(4095 * v) / 4096 for v in (0.45, 0.15, 0.45, 0.15)]
    assert out["mix"] == pytest.approx((q[0], q[1], -q[2], -q[3]))
    assert out["stop"] == ((0.0, 0.0, 0.0, 0.0), ("stop",) * 4)


def test_probe_nack_skips_reset_and_uses_undefined_prescale() -> None:
    pca = PCA9685()
    bus = make_bus(pca)
    bus.add_fault(F.addr_nack(0x40, nth=1))
    out: dict[str, object] = {}

    def app() -> None:
        drv = Adafruit_PWMServoDriver(0x40, Wire)
        out["begin"] = drv.begin()
        drv.set_pwm_freq(950)
        out["prescale"] = pca.prescale

    run(bus, app, 100)
    assert out["begin"] is False and out["prescale"] == 3


def test_power_loss_nacks_then_por_state_drops_led_writes_into_on_l() -> None:
    pca = PCA9685()
    world = MotorWorld()
    TB6612(pca, world)
    bus = make_bus(pca)
    out: dict[str, object] = {}

    def app() -> None:
        m = MotionLib(MotionConfig(pwmFreqHz=950, maxDuty01=1.0))
        m.begin()
        m.drive(0.5, 0.0, 0.0)
        out["driving"] = world.duties
        bus.add_fault(F.power_loss(0x40, duration_ns=5 * MS, nth=1))
        drv = m.pwm
        out["read_fail"] = drv.read8(0x01)                       # returns the register address
        out["off"] = world.duties
        from emu.freertos import vTaskDelay
        vTaskDelay(10)
        m.drive(0.5, 0.0, 0.0)                                   # begin() skipped after POR
        out["after"] = (world.duties, pca.mode1, pca.regs.values[0x06 + 4 * 7])

    run(bus, app, 200)
    assert out["driving"][0] > 0.49                               # type: ignore[index]
    assert out["read_fail"] == 0x01
    assert out["off"] == (0.0, 0.0, 0.0, 0.0)
    duties, mode1, on_l7 = out["after"]  # type: ignore[misc]
    assert duties == (0.0, 0.0, 0.0, 0.0) and mode1 == 0x11 and on_l7 == (2048 >> 8)

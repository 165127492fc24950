"""PMW3901 over the SPI bus: identity, the motion registers following the world's ground motion,
the SPI timing and checks, and the GroundSensorsLib driver port on a kernel."""

from __future__ import annotations

import math

import pytest

from devices.pmw3901 import COUNTS_PER_RAD, PMW3901
from devices.spi_bus import SPIBus, controller_clock_hz
from emu.arduino import HIGH, LOW, OUTPUT, digitalWrite, pinMode
from emu.kernel import Kernel
from emu.spi import MSBFIRST, SPI, SPI_MODE0, SPI_MODE3, SPISettings
from services.drivers.ground_sensors_lib import DEFAULT_CS_PIN, GroundSensorsLib
from world.truth import Pose
from world.world import World

CS = DEFAULT_CS_PIN


class ArcWorld:
    """A robot driving forward at ``v`` mm/s while turning at ``w`` rad/s from the origin."""

    def __init__(self, v: float, w: float) -> None:
        self.v, self.w, self.t_ns = v, w, 0

    def advance_to(self, t_ns: int) -> None:
        self.t_ns = max(self.t_ns, t_ns)

    def pose(self) -> Pose:
        t = self.t_ns / 1e9
        if self.w == 0:
            return Pose(self.v * t, 0.0, 0.0)
        r = self.v / self.w
        return Pose(r * math.sin(self.w * t), r * (1 - math.cos(self.w * t)),
                    math.remainder(self.w * t, 2 * math.pi))


class SpinWorld(ArcWorld):
    """A robot turning on the spot at ``w`` rad/s."""

    def __init__(self, w: float) -> None:
        super().__init__(0.0, w)

    def pose(self) -> Pose:
        return Pose(0.0, 0.0, math.remainder(self.w * self.t_ns / 1e9, 2 * math.pi))


def _rig(world, **kw) -> tuple[Kernel, SPIBus, PMW3901]:
    k = Kernel(seed=1)
    bus = SPIBus()
    chip = PMW3901(world, CS, **kw)
    bus.attach_device(chip)
    bus.attach(k)
    bus.record = True
    k.hw["spi2"] = bus
    return k, bus, chip


def _run(k: Kernel, body, until_ms: float = 10_000.0) -> dict:
    out: dict = {}

    def app_main() -> None:
        out["result"] = body()
    k.run(app_main, until_ms=until_ms)
    assert k.failed is None, k.failed
    return out


def _poll(period_ms: int, n: int, world=None):
    from emu.freertos import vTaskDelay

    def body():
        from emu.kernel import current_kernel
        k = current_kernel()
        g = GroundSensorsLib()
        assert g.begin()
        reads, times = [], [k.now_ns]
        for _ in range(n):
            vTaskDelay(period_ms)
            reads.append(g.read_motion(0))
            times.append(k.now_ns)
        return reads if world is None else (reads, times)
    return body


def test_begin_checks_the_identity_and_a_missing_chip_fails() -> None:
    k, bus, chip = _rig(ArcWorld(0.0, 0.0))
    assert _run(k, lambda: GroundSensorsLib().begin())["result"] is True
    assert chip.regs[0x00] == 0x49 and chip.timing_violations == 0
    k2 = Kernel()
    k2.hw["spi2"] = SPIBus()  # nothing on the CS pin: MISO reads the pull-up's 0xFF
    assert _run(k2, lambda: GroundSensorsLib().begin())["result"] is False


@pytest.mark.parametrize("v,w", [(100.0, 0.0), (80.0, 1.0), (60.0, -2.5)])
def test_motion_counts_follow_the_ground_motion_in_the_body_frame(v: float, w: float) -> None:
    # a sensor at the centre of a robot driving forward at v sees v along X whatever it turns
    k, bus, chip = _rig(ArcWorld(v, w))
    reads, times = _run(k, _poll(10, 200, world=True))["result"]
    sx, sy = sum(r[0] for r in reads), sum(r[1] for r in reads)
    per_mm = COUNTS_PER_RAD / 80.0  # the default height
    # each read latches about 0.8 ms before it returns (the deltas' four reads follow Motion's)
    for r, t0, t1 in zip(reads, times[:-1], times[1:], strict=True):
        assert r[0] == pytest.approx(v * (t1 - t0) / 1e9 * per_mm, rel=0.02, abs=2)
    assert sx == pytest.approx(v * (times[-1] - times[0]) / 1e9 * per_mm, rel=0.002, abs=2)
    assert abs(sy) <= 0.005 * abs(sx) + 2


def test_an_offset_sensor_sees_the_rotation_and_a_higher_one_counts_less() -> None:
    # turning on the spot at 1 rad/s, a sensor 50 mm ahead moves left at 50 mm/s
    k, _, chip = _rig(SpinWorld(1.0), offset_mm=(50.0, 0.0), height_mm=160.0)
    reads, times = _run(k, _poll(10, 100, world=True))["result"]
    sy = sum(r[1] for r in reads)
    t_s = (times[-1] - times[0]) / 1e9
    assert sy == pytest.approx(50.0 * 1.0 * t_s * COUNTS_PER_RAD / 160.0, rel=0.01)
    assert abs(sum(r[0] for r in reads)) < 0.02 * sy + 2


def test_out_of_focus_reports_nothing() -> None:
    k, _, chip = _rig(ArcWorld(100.0, 0.0), height_mm=30.0)
    reads = _run(k, _poll(10, 20))["result"]
    assert all(r == (0, 0) for r in reads) and chip.regs[0x07] == 0


def test_deltas_saturate_at_int16() -> None:
    k, _, chip = _rig(ArcWorld(2000.0, 0.0))  # 2 m/s for 1 s: 12 000 counts/s... at 80 mm
    reads = _run(k, _poll(5000, 1))["result"]
    assert reads[0][0] == 32767


def test_the_real_world_drives_the_counts() -> None:
    world = World()
    k, _, chip = _rig(world)

    def body():
        from emu.freertos import vTaskDelay
        g = GroundSensorsLib()
        assert g.begin()
        p0 = world.pose()
        world.set_motor_duties((0.6, 0.6, 0.6, 0.6), k.now_ns)
        total = [0, 0]
        for _ in range(100):
            vTaskDelay(10)
            dx, dy = g.read_motion(0)
            total[0] += dx
            total[1] += dy
        world.advance_to(k.now_ns)
        p1 = world.pose()
        return total, math.hypot(p1.x_mm - p0.x_mm, p1.y_mm - p0.y_mm)
    (cx, cy), dist = _run(k, body)["result"]
    assert dist > 10.0
    # the path is nearly straight: the counts' length is the distance driven
    assert math.hypot(cx, cy) == pytest.approx(dist * COUNTS_PER_RAD / 80.0, rel=0.05)


def test_a_read_costs_its_task_cpu_and_keeps_the_datasheet_timing() -> None:
    k, bus, chip = _rig(ArcWorld(0.0, 0.0))

    def body():
        g = GroundSensorsLib()
        g.begin()
        t0 = k.now_ns
        g.read_motion(0)
        return k.now_ns - t0
    ns = _run(k, body)["result"]
    # 5 register reads of 2 bytes at 2 MHz (4 us + 1 us each) and 200 us of waits each
    assert ns == 5 * (2 * (1_000 + 4_000) + 200_000)
    assert chip.timing_violations == 0
    assert all(r.cs_pin == CS for r in bus.log)


def test_reading_the_data_byte_too_soon_violates_t_srad() -> None:
    k, bus, chip = _rig(ArcWorld(0.0, 0.0))

    def body():
        SPI.begin()
        pinMode(CS, OUTPUT)
        SPI.beginTransaction(SPISettings(2_000_000, MSBFIRST, SPI_MODE3))
        digitalWrite(CS, LOW)
        v = SPI.transfer(bytes([0x00, 0x00]))  # address and data back to back
        digitalWrite(CS, HIGH)
        SPI.endTransaction()
        return v
    assert _run(k, body)["result"][1] == 0x00
    assert chip.timing_violations == 1


def test_a_wrong_mode_is_reported_and_the_byte_lost() -> None:
    k, bus, chip = _rig(ArcWorld(0.0, 0.0))
    k.stop_on = "never"

    def body():
        SPI.begin()
        pinMode(CS, OUTPUT)
        SPI.beginTransaction(SPISettings(2_000_000, MSBFIRST, SPI_MODE0))
        digitalWrite(CS, LOW)
        v = SPI.transfer(0x00)
        digitalWrite(CS, HIGH)
        SPI.endTransaction()
        return v
    assert _run(k, body)["result"] == 0xFF
    assert [f.kind for f in k.findings] == ["spi_config"]


def test_controller_clock_and_bad_settings() -> None:
    assert controller_clock_hz(2_000_000) == 2_000_000
    assert controller_clock_hz(3_000_000) == 80_000_000 // 27
    with pytest.raises(ValueError, match="dataMode"):
        SPISettings(1_000_000, MSBFIRST, 7)
    with pytest.raises(ValueError, match="positive"):
        PMW3901(None, CS, height_mm=0)
    bus = SPIBus()
    with pytest.raises(ValueError, match="data pins"):
        bus.attach_device(PMW3901(None, 7))

"""The bus engine: timing arithmetic, ACK/NACK, faults, conflicts, trace events."""

from __future__ import annotations

import pytest

from devices import faults as F
from devices.i2c_bus import (
    DEFAULT_OVERHEAD_NS,
    NACK_ADDR,
    NACK_DATA,
    OK,
    TIMEOUT,
    I2CBus,
    I2CDevice,
)
from tests.devices.helpers import FakeKernel


class Mem(I2CDevice):
    """A 256-byte memory with a register pointer (like an EEPROM)."""

    def __init__(self, addr: int = 0x50) -> None:
        super().__init__()
        self.addresses = (addr,)
        self.mem = bytearray(range(256))
        self.ptr = 0
        self.resets = 0
        self.nack_from: int | None = None

    def i2c_write(self, addr: int, data: bytes, t_ns: int) -> int:
        if not data:
            return 0
        self.ptr = data[0]
        n = len(data) if self.nack_from is None else min(len(data), self.nack_from)
        for i, b in enumerate(data[1:n]):
            self.mem[(self.ptr + i) & 0xFF] = b
        return n

    def i2c_read(self, addr: int, n: int, t_ns: int) -> bytes:
        out = bytes(self.mem[(self.ptr + i) & 0xFF] for i in range(n))
        self.ptr = (self.ptr + n) & 0xFF
        return out

    def power_on_reset(self, t_ns: int) -> None:
        self.resets += 1
        self.mem = bytearray(256)


def bus_with(dev: I2CDevice, freq: int = 400_000, overhead: int = DEFAULT_OVERHEAD_NS
             ) -> tuple[I2CBus, FakeKernel]:
    bus = I2CBus(freq_hz=freq, overhead_ns=overhead)
    bus.record = True
    bus.attach_device(dev)
    k = FakeKernel()
    bus.attach(k)
    return bus, k


def test_bit_and_byte_times() -> None:
    bus = I2CBus(freq_hz=400_000)
    assert bus.bits_ns(1) == 2_500
    assert bus.wire_ns(1) == 9 * 2_500 + 2 * 2_500          # START + byte + STOP
    bus.freq_hz = 100_000
    assert bus.wire_ns(3) == (27 + 2) * 10_000
    bus.freq_hz = 1_000_000
    assert bus.wire_ns(33, segments=2) == (9 * 33 + 3) * 1_000


def test_write_read_timing_and_events() -> None:
    dev = Mem()
    bus, k = bus_with(dev)
    code, data, ns = bus.transfer(0x50, b"\x10", 4, now_ns=1_000)
    assert code == OK and data == bytes([0x10, 0x11, 0x12, 0x13])
    # START, addr+W, reg, Sr, addr+R, 4 bytes, STOP = 1 + 18 + 1 + 45 + 1 = 66 bits
    assert ns == DEFAULT_OVERHEAD_NS + 66 * 2_500
    ev = [f for kind, f in k.events if kind == "i2c"]
    assert [(e["rw"], e["nbytes"], e["result"]) for e in ev] == [("w", 1, "ok"), ("r", 4, "ok")]
    assert ev[0]["start_ns"] == 1_000 + DEFAULT_OVERHEAD_NS
    assert ev[0]["dur_ns"] == 19 * 2_500
    assert ev[1]["start_ns"] == ev[0]["start_ns"] + ev[0]["dur_ns"]
    assert set(ev[0]) >= {"bus", "addr", "rw", "nbytes", "start_ns", "dur_ns", "result"}


def test_address_nack_and_probe() -> None:
    bus, k = bus_with(Mem())
    code, _, ns = bus.transfer(0x51, b"", 0, now_ns=0)
    assert code == NACK_ADDR and ns == DEFAULT_OVERHEAD_NS + 11 * 2_500
    code, _, _ = bus.transfer(0x50, b"", 0, now_ns=ns)
    assert code == OK
    code, data, _ = bus.transfer(0x51, None, 3, now_ns=10**6)
    assert code == NACK_ADDR and data == b""


def test_device_data_nack_stops_the_transfer() -> None:
    dev = Mem()
    dev.nack_from = 2                      # reg + 1 byte accepted, the 3rd byte NACKed
    bus, _ = bus_with(dev)
    code, _, ns = bus.transfer(0x50, b"\x00\xaa\xbb\xcc", 0, now_ns=0)
    assert code == NACK_DATA
    assert ns == DEFAULT_OVERHEAD_NS + (1 + 9 * 4 + 1) * 2_500
    assert dev.mem[0] == 0xAA and dev.mem[1] == 1


def test_fault_triggers_nth_time_probability() -> None:
    dev = Mem()
    bus, k = bus_with(dev)
    f = bus.add_fault(F.addr_nack(0x50, nth=3, count=2))
    codes = [bus.transfer(0x50, b"\x00", 0, now_ns=i * 10**6)[0] for i in range(6)]
    assert codes == [OK, OK, NACK_ADDR, NACK_ADDR, OK, OK]
    assert f.fired == 2
    bus.clear_faults()
    bus.add_fault(F.addr_nack(0x50, at_ns=20 * 10**6, until_ns=30 * 10**6, count=None))
    codes = [bus.transfer(0x50, b"\x00", 0, now_ns=t * 10**6)[0] for t in (19, 20, 25, 30)]
    assert codes == [OK, NACK_ADDR, NACK_ADDR, OK]
    bus.clear_faults()
    bus.add_fault(F.addr_nack(0x50, probability=0.5, count=None))
    codes = [bus.transfer(0x50, b"\x00", 0, now_ns=(40 + i) * 10**6)[0] for i in range(200)]
    n = codes.count(NACK_ADDR)
    assert 70 < n < 130
    # same seed, same draws
    bus2, _ = bus_with(Mem())
    bus2.add_fault(F.addr_nack(0x50, probability=0.5, count=None))
    codes2 = [bus2.transfer(0x50, b"\x00", 0, now_ns=(40 + i) * 10**6)[0] for i in range(200)]
    assert codes2 == codes


def test_data_nack_fault_delivers_only_the_bytes_before() -> None:
    dev = Mem()
    bus, _ = bus_with(dev)
    bus.add_fault(F.data_nack(0x50, byte_index=2))
    code, _, _ = bus.transfer(0x50, b"\x05\x01\x02\x03", 0, now_ns=0)
    assert code == NACK_DATA
    assert dev.mem[5] == 0x01 and dev.mem[6] == 6
    assert bus.log[-1].data == b"\x05\x01\x02"


def test_timeout_fault_blocks_for_the_wire_timeout() -> None:
    dev = Mem()
    bus, _ = bus_with(dev)
    bus.add_fault(F.timeout(0x50))
    code, _, ns = bus.transfer(0x50, b"\x07\x99", 0, now_ns=0, timeout_ns=100_000_000)
    assert code == TIMEOUT and ns == 100_000_000
    assert dev.mem[7] == 7
    bus.add_fault(F.timeout(0x50, stretch_ns=2_000_000))
    t = 200_000_000
    code, _, ns = bus.transfer(0x50, b"\x07\x99", 0, now_ns=t, timeout_ns=100_000_000)
    assert code == OK and ns == DEFAULT_OVERHEAD_NS + 2_000_000 + 29 * 2_500
    code, _, ns = bus.transfer(0x50, b"\x07", 1, now_ns=2 * t, timeout_ns=100_000)
    assert code == TIMEOUT and ns == 100_000          # a transfer longer than the timeout


def test_corrupt_fault_flips_read_bits() -> None:
    bus, _ = bus_with(Mem())
    bus.add_fault(F.corrupt(0x50, byte_index=1, xor_mask=0x80))
    _, data, _ = bus.transfer(0x50, b"\x20", 3, now_ns=0)
    assert data == bytes([0x20, 0x21 ^ 0x80, 0x22])
    _, data, _ = bus.transfer(0x50, b"\x20", 3, now_ns=0)
    assert data == bytes([0x20, 0x21, 0x22])


def test_power_loss_nacks_then_power_on_state() -> None:
    dev = Mem()
    bus, k = bus_with(dev)
    bus.add_fault(F.power_loss(0x50, duration_ns=5_000_000, nth=2))
    assert bus.transfer(0x50, b"\x00", 1, now_ns=0)[0] == OK
    assert bus.transfer(0x50, b"\x00", 1, now_ns=1_000_000)[0] == NACK_ADDR
    assert not dev.powered
    assert bus.transfer(0x50, b"\x00", 1, now_ns=3_000_000)[0] == NACK_ADDR
    code, data, _ = bus.transfer(0x50, b"\x03", 1, now_ns=7_000_000)
    assert code == OK and dev.powered and dev.resets == 1 and data == b"\x00"
    # a timed power loss is scheduled with call_at on the attached kernel
    bus.add_fault(F.power_loss(0x50, at_ns=10_000_000, duration_ns=1_000_000))
    k.advance(10_000_000)
    assert not dev.powered
    k.advance(11_000_000)
    assert dev.powered and dev.resets == 2


def test_sda_stuck_until_nine_clocks() -> None:
    bus, k = bus_with(Mem())
    bus.add_fault(F.sda_stuck(0x50, nth=1, clocks=9))
    code, _, ns = bus.transfer(0x50, b"\x00", 1, now_ns=0)
    assert code == TIMEOUT and bus.stuck
    assert bus.transfer(0x50, b"\x00", 1, now_ns=ns)[0] == TIMEOUT
    assert bus._sda_driver() == 0
    for i in range(8):
        bus._on_scl(6, 0, 10**6 + i)
        bus._on_scl(6, 1, 10**6 + i)
    assert bus.stuck
    bus._on_scl(6, 0, 2 * 10**6)
    bus._on_scl(6, 1, 2 * 10**6)
    assert not bus.stuck and bus._sda_driver() is None
    assert bus.transfer(0x50, b"\x00", 1, now_ns=3 * 10**6)[0] == OK


def test_overlap_is_reported_and_serialised() -> None:
    bus, k = bus_with(Mem())
    a, b = object(), object()
    _, _, ns = bus.transfer(0x50, b"\x00", 32, now_ns=0, task=a)
    code, _, ns2 = bus.transfer(0x50, b"\x00", 1, now_ns=200_000, task=b)
    assert code == OK
    assert [f[0] for f in k.findings] == ["bus_conflict"]
    assert bus.conflicts[0]["kind"] == "overlap"
    assert 200_000 + ns2 > ns + 19 * 2_500        # it waited for the first one


def test_interleaved_pointer_is_reported() -> None:
    bus, k = bus_with(Mem())
    a, b = object(), object()
    bus.transfer(0x50, b"\x10", 0, now_ns=0, task=a)
    bus.transfer(0x50, b"\x20", 0, now_ns=10**6, task=b)
    bus.transfer(0x50, None, 2, now_ns=2 * 10**6, task=a)   # a reads b's pointer
    assert [f[0] for f in k.findings] == ["bus_conflict"]
    assert bus.conflicts[-1]["kind"] == "interleave"
    bus.transfer(0x50, b"\x10", 0, now_ns=3 * 10**6, task=a)
    bus.transfer(0x50, None, 2, now_ns=4 * 10**6, task=a)
    assert len(k.findings) == 1


def test_attach_rejects_address_clash() -> None:
    bus = I2CBus()
    bus.attach_device(Mem(0x50))
    with pytest.raises(ValueError):
        bus.attach_device(Mem(0x50))

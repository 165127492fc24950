"""I2C bus: 7-bit addressing, per-transaction timing from the SCL clock, faults, conflict checks.

Timing model (one controller transaction = one ESP-IDF `i2c_master_cmd_begin`):

    total = overhead_ns + bit_time * (START + 9 * bytes_incl_address [+ Sr + 9 * read bytes] + STOP)

START, repeated START and STOP each count one bit time; every byte (the address byte included)
is 9 bit times (8 data + ACK/NACK). At 400 kHz a bit is 2.5 us, a byte 22.5 us.

`DEFAULT_OVERHEAD_NS` = 100 us per transaction: the ESP32-S3 arduino-esp32 (2.x/3.x) Wire
sits on the ESP-IDF i2c driver, which for every transfer builds a command link, takes the
driver's own mutex, resets the controller FSM, programs the command registers and then waits for
the end-of-transaction interrupt to post to a queue and wake the caller. The spec assumes 50-150
us for that (`dev-vl53l5cx.md` section 13: 36-41 ms per 1,440-byte frame against 33.7 ms of wire
time; 0.16-0.47 s over the 3,162 transactions of the VL53L5CX bring-up); 100 us is the midpoint
and gives both of the spec's mid estimates. Set `bus.overhead_ns` to explore the range.

The caller (emu.wire.TwoWire) blocks for `total` with `k.block_ns`. Device side effects are
applied when the transaction is issued, each with the virtual time at which its bytes are on
the wire (a write lands at the end of its data, a read is sampled when its data starts), so the
model needs one block per transaction (the 86 KiB VL53L5CX download is 2,869 of them).

Checks: a transaction whose wire time overlaps the previous one (two controllers, or Wire's lock
bypassed) is reported with `k.report("bus_conflict", ...)` and serialised after it; a read that
continues a register pointer set by a different task (firmware bypassing the bus mutex between
the pointer write and the read) is reported as a `bus_conflict` too. Every transaction is sent to
`k.i2c_event(bus, addr, rw, nbytes, start_ns, dur_ns, result)` (an "i2c" event for monitors that
take only events); a write-read gives a "w" and an "r" event.
"""

from __future__ import annotations

import random
from collections.abc import Callable
from typing import Any, NamedTuple

from devices import faults as F

OK = 0
NACK_ADDR = 2
NACK_DATA = 3
OTHER = 4
TIMEOUT = 5
RESULT_NAMES = {OK: "ok", NACK_ADDR: "addr_nack", NACK_DATA: "data_nack", OTHER: "error",
                TIMEOUT: "timeout"}

DEFAULT_OVERHEAD_NS = 100_000
DEFAULT_SDA_PIN = 5   # XIAO ESP32-S3: SDA GPIO5, SCL GPIO6 (firmware-tasks.md section 4 step 4)
DEFAULT_SCL_PIN = 6


class I2CRecord(NamedTuple):
    """One bus segment as recorded for tests: wire start, address, "w"/"r", bytes, result."""

    t_ns: int
    addr: int
    rw: str
    data: bytes
    result: int
    dur_ns: int
    task: Any


class I2CDevice:
    """Base of a chip on the bus: presence/ACK, write and read hooks, power state."""

    name = "i2c-device"
    addresses: tuple[int, ...] = ()

    def __init__(self, clock: Callable[[], int] | None = None) -> None:
        self.clock = clock
        self.kernel: Any = None
        self.powered = True

    def now(self) -> int:
        """Current virtual time from the clock callable or the attached kernel."""
        if self.clock is not None:
            return self.clock()
        if self.kernel is not None:
            return self.kernel.now_ns
        return 0

    def attach(self, kernel: Any) -> None:
        """Bind to a kernel (events, timers, rng)."""
        self.kernel = kernel

    def i2c_present(self, addr: int, t_ns: int) -> bool:
        """ACK the address byte (device powered and listening)."""
        return True

    def i2c_write(self, addr: int, data: bytes, t_ns: int) -> int:
        """Receive a write's data bytes; returns how many were ACKed (len(data) = all)."""
        return len(data)

    def i2c_read(self, addr: int, n: int, t_ns: int) -> bytes:
        """Return n bytes for a read."""
        return bytes(n)

    def power_on_reset(self, t_ns: int) -> None:
        """Return to the power-on state."""

    def on_power_off(self, t_ns: int) -> None:
        """Hook for outputs that die with the supply."""

    def set_power(self, on: bool, t_ns: int | None = None) -> None:
        """Switch the chip's supply; it NACKs while off and comes back in power-on state."""
        t = self.now() if t_ns is None else t_ns
        if on and not self.powered:
            self.powered = True
            self.power_on_reset(t)
        elif not on and self.powered:
            self.powered = False
            self.on_power_off(t)


class _BitTimes(dict[int, int]):
    """Durations in ns of n bit times at one SCL clock, round(n * 1e9 / freq_hz), memoised."""

    def __init__(self, freq_hz: float) -> None:
        super().__init__()
        self.freq_hz = freq_hz

    def __missing__(self, bits: int) -> int:
        ns = self[bits] = round(bits * (1e9 / self.freq_hz))
        return ns


class _Stuck:
    __slots__ = ("addr", "clocks_left", "since_ns", "until_ns")

    def __init__(self, addr: int | None, clocks: int, since_ns: int,
                 duration_ns: int | None = None) -> None:
        self.addr = addr
        self.clocks_left = clocks
        self.since_ns = since_ns
        self.until_ns = None if duration_ns is None else since_ns + duration_ns


class I2CBus:
    """The shared I2C bus: devices by 7-bit address, timing, faults and the trace."""

    def __init__(self, name: str = "i2c0", *, freq_hz: int = 100_000,
                 overhead_ns: int = DEFAULT_OVERHEAD_NS, sda_pin: int = DEFAULT_SDA_PIN,
                 scl_pin: int = DEFAULT_SCL_PIN, auto_clear: bool = False) -> None:
        self.name = name
        self.freq_hz = freq_hz
        self.overhead_ns = overhead_ns
        self.sda_pin = sda_pin
        self.scl_pin = scl_pin
        self.auto_clear = auto_clear      # ESP-IDF's FSM reset clocks the bus itself; off = only
        self.devices: dict[int, I2CDevice] = {}   # the firmware's bit-banged recovery clears it
        self.faults: list[F.Fault] = []
        self.kernel: Any = None
        self.busy_until = 0
        self.record = False
        self.log: list[I2CRecord] = []
        self.n_transactions = 0
        self.n_segments = 0
        self.busy_ns = 0
        self.conflicts: list[dict[str, Any]] = []
        self._stuck: _Stuck | None = None
        self._timed: list[F.Fault] = []
        self._restores: list[tuple[int, int]] = []
        self._ptr_owner: dict[int, Any] = {}
        self._reported: set[tuple[Any, ...]] = set()
        self._scl_level = 1
        self._rng: random.Random | None = None
        self.on_transaction: Callable[[I2CRecord], None] | None = None
        self._bit_ns = _BitTimes(freq_hz)

    # ---- assembly -------------------------------------------------------------------------
    def attach_device(self, dev: I2CDevice, addresses: tuple[int, ...] | None = None) -> I2CDevice:
        """Connect a chip at its addresses (default: dev.addresses)."""
        for a in addresses or dev.addresses:
            if a in self.devices and self.devices[a] is not dev:
                raise ValueError(f"address 0x{a:02X} already taken on {self.name}")
            self.devices[a] = dev
        if self.kernel is not None:
            dev.attach(self.kernel)
        return dev

    def attach(self, kernel: Any) -> None:
        """Bind to a kernel: SDA driver and SCL listener on k.pins, timers, devices (idempotent)."""
        if self.kernel is kernel:
            return
        self.kernel = kernel
        self._rng = kernel.rng(f"i2c.{self.name}.faults") if hasattr(kernel, "rng") else None
        pins = getattr(kernel, "pins", None)
        if pins is not None:
            pins.set_driver(self.sda_pin, self._sda_driver)
            pins.add_listener(self.scl_pin, self._on_scl)
        for dev in set(self.devices.values()):
            dev.attach(kernel)
        for f in self._timed:
            self._schedule_timed(f)
        for t_on, addr in self._restores:
            self._schedule_restore(t_on, addr)

    def add_fault(self, fault: F.Fault) -> F.Fault:
        """Arm a fault (see devices.faults)."""
        if fault.kind in (F.SDA_STUCK, F.POWER_LOSS) and fault.time_only:
            if fault.at_ns is None:
                fault.at_ns = 0
            self._timed.append(fault)
            if self.kernel is not None:
                self._schedule_timed(fault)
        else:
            self.faults.append(fault)
        return fault

    def clear_faults(self) -> None:
        """Disarm every fault (a stuck bus stays stuck until clocked free)."""
        self.faults.clear()
        self._timed.clear()

    @property
    def stuck(self) -> bool:
        """True while a device holds SDA low."""
        return self._stuck is not None

    # ---- timing ---------------------------------------------------------------------------
    def bits_ns(self, bits: int) -> int:
        """Duration of `bits` SCL bit times at the current clock."""
        return (bits * 1_000_000_000 + self.freq_hz // 2) // self.freq_hz

    def wire_ns(self, nbytes: int, segments: int = 1) -> int:
        """Wire time of a transaction with nbytes (address bytes included) and START/Sr count."""
        return self.bits_ns(9 * nbytes + segments + 1)

    # ---- transactions ---------------------------------------------------------------------
    def transfer(self, addr: int, wdata: bytes | None, rlen: int, now_ns: int,
                 timeout_ns: int | None = None, task: Any = None) -> tuple[int, bytes, int]:
        """Run one controller transaction; returns (code, read bytes, total ns to block).

        wdata None = read only; wdata b"" = address-only write; rlen > 0 after a write = write,
        repeated START, read. Codes: 0 ok, 2 address NACK, 3 data NACK, 5 timeout.
        """
        self.n_transactions += 1
        if self._timed or self._restores:
            self._activate(now_ns)
        start = now_ns + self.overhead_ns
        if start < self.busy_until:
            self._conflict_overlap(addr, start, task)
            start = self.busy_until
        ns = self._bit_ns
        if ns.freq_hz != self.freq_hz:
            ns = self._bit_ns = _BitTimes(self.freq_hz)
        fired = self._fire(addr, wdata, rlen, start) if self.faults else None
        if self._stuck is not None:
            self._release_if_over(start)
        if fired is not None or self._stuck is not None:
            fired = fired or {}
            # ---- a device holds SDA low: START cannot be generated (arbitration lost -> timeout)
            if self._stuck is not None or F.SDA_STUCK in fired:
                if self._stuck is None:
                    f = fired[F.SDA_STUCK]
                    self._stuck = _Stuck(addr, f.clocks, start, f.duration_ns)
                    self._event("i2c_sda_stuck", addr=addr, clocks=f.clocks)
                dur = ns[10]
                self._finish_segment(addr, "w" if wdata is not None else "r", b"", start, dur,
                                     TIMEOUT, task)
                if self.auto_clear:
                    self._release(start + dur)
                return TIMEOUT, b"", start - now_ns + dur
            if F.POWER_LOSS in fired:
                f = fired[F.POWER_LOSS]
                self._power_off(f.addr if f.addr is not None else addr, start, f.duration_ns)
        dev = self.devices.get(addr)
        bits = 1                                            # START
        rdata = b""
        # ---- write part
        if wdata is not None:
            bits += 9
            if (dev is None or not dev.powered or not dev.i2c_present(addr, start)
                    or (fired and F.ADDR_NACK in fired and fired[F.ADDR_NACK].rw != "r")):
                return self._end(addr, "w", b"", start, bits + 1, ns, NACK_ADDR, now_ns, task,
                                 timeout_ns)
            if fired and F.TIMEOUT in fired:
                r = self._stretch(addr, "w", start, bits, ns, fired[F.TIMEOUT], now_ns, task,
                                  timeout_ns)
                if r is not None:
                    return r
                start += fired[F.TIMEOUT].stretch_ns or 0
            n = len(wdata)
            nack_at = None
            if fired and F.DATA_NACK in fired:
                nack_at = fired[F.DATA_NACK].byte_index or 0
                deliver = wdata[:nack_at]
            else:
                deliver = wdata
            acked = dev.i2c_write(addr, deliver, start + ns[bits + 9 * len(deliver)])
            if acked < len(deliver):
                nack_at = acked
            if nack_at is not None:
                bits += 9 * (nack_at + 1)
                self._ptr_owner[addr] = task
                return self._end(addr, "w", wdata[:nack_at + 1], start, bits + 1, ns, NACK_DATA,
                                 now_ns, task, timeout_ns)
            bits += 9 * n
            if n:
                self._ptr_owner[addr] = task
            if rlen:
                # split: the write segment is recorded now, the read continues after Sr
                wdur = ns[bits]
                self._finish_segment(addr, "w", wdata, start, wdur, OK, task)
                start += wdur
                bits = 1                                    # repeated START
        # ---- read part
        if wdata is None or rlen:
            bits += 9
            if (dev is None or not dev.powered or not dev.i2c_present(addr, start)
                    or (fired and F.ADDR_NACK in fired
                        and (wdata is None or fired[F.ADDR_NACK].rw == "r"))):
                return self._end(addr, "r", b"", start, bits + 1, ns, NACK_ADDR, now_ns, task,
                                 timeout_ns)
            if wdata is None:
                if fired and F.TIMEOUT in fired:
                    r = self._stretch(addr, "r", start, bits, ns, fired[F.TIMEOUT], now_ns, task,
                                      timeout_ns)
                    if r is not None:
                        return r
                    start += fired[F.TIMEOUT].stretch_ns or 0
                owner = self._ptr_owner.get(addr)
                if owner is not task and owner is not None and task is not None:
                    self._conflict_interleave(addr, owner, task, start)
            self._ptr_owner[addr] = task
            rdata = dev.i2c_read(addr, rlen, start + ns[bits])
            if fired and F.CORRUPT in fired:
                rdata = self._corrupt(rdata, fired[F.CORRUPT])
            bits += 9 * rlen
            rw, data = "r", rdata
        else:
            rw, data = "w", wdata
        # ---- STOP: the last segment ends (unless the Wire timeout cut it first)
        bits += 1
        dur = ns[bits]
        end = start + dur
        if timeout_ns is not None and end - now_ns > timeout_ns:
            return self._end(addr, rw, data, start, bits, ns, OK, now_ns, task, timeout_ns)
        self._finish_segment(addr, rw, data, start, dur, OK, task)
        return OK, rdata, end - now_ns

    # ---- helpers --------------------------------------------------------------------------
    def _end(self, addr: int, rw: str, data: bytes, start: int, bits: int, ns: _BitTimes,
             code: int, now_ns: int, task: Any,
             timeout_ns: int | None) -> tuple[int, bytes, int]:
        dur = ns[bits]
        end = start + dur
        if timeout_ns is not None and end - now_ns > timeout_ns:
            code = TIMEOUT
            end = now_ns + timeout_ns
            dur = max(0, end - start)
        self._finish_segment(addr, rw, data, start, dur, code, task)
        return code, b"", end - now_ns

    def _finish_segment(self, addr: int, rw: str, data: bytes, start: int, dur: int, code: int,
                        task: Any) -> None:
        self.n_segments += 1
        self.busy_ns += dur
        self.busy_until = start + dur
        k = self.kernel
        h = getattr(k, "_h", None)  # kernel hooks: any i2c handler or recorder? (a fake: monitors)
        if k is not None and ((h.i2c or k._rec is not None) if h is not None else k.monitors):
            k.i2c_event(self.name, addr, rw, len(data), start, dur, RESULT_NAMES[code])
        if self.record or self.on_transaction is not None:
            self._record(addr, rw, data, start, dur, code, task)

    def _record(self, addr: int, rw: str, data: bytes, start: int, dur: int, code: int,
                task: Any) -> None:
        rec = I2CRecord(start, addr, rw, bytes(data), code, dur, task)
        if self.record:
            self.log.append(rec)
        if self.on_transaction is not None:
            self.on_transaction(rec)

    def _stretch(self, addr: int, rw: str, start: int, bits: int, ns: _BitTimes, f: F.Fault,
                 now_ns: int, task: Any, timeout_ns: int | None) -> tuple[int, bytes, int] | None:
        stretch = f.stretch_ns
        limit = timeout_ns if timeout_ns is not None else 1_000_000_000
        if stretch is not None and (start - now_ns) + ns[bits] + stretch < limit:
            return None
        end = now_ns + limit
        self._finish_segment(addr, rw, b"", start, max(0, end - start), TIMEOUT, task)
        return TIMEOUT, b"", end - now_ns

    def _corrupt(self, data: bytes, f: F.Fault) -> bytes:
        if not data:
            return data
        rng = self._rng or random.Random(0)
        i = f.byte_index if f.byte_index is not None else rng.randrange(len(data))
        i = min(i, len(data) - 1)
        mask = f.xor_mask if f.xor_mask is not None else rng.randrange(1, 256)
        b = bytearray(data)
        b[i] ^= mask
        return bytes(b)

    def _fire(self, addr: int, wdata: bytes | None, rlen: int, t: int) -> dict[str, F.Fault] | None:
        out: dict[str, F.Fault] = {}
        rng = self._rng
        first = "w" if wdata is not None else "r"
        for f in self.faults:
            kind = f.kind
            if kind == F.DATA_NACK:
                if wdata is None or len(wdata) <= (f.byte_index or 0):
                    continue
                ph = "w"
            elif kind == F.CORRUPT:
                if not rlen:
                    continue
                ph = "r"
            elif f.rw is None:
                ph = first
            elif f.rw == "w":
                if wdata is None:
                    continue
                ph = "w"
            else:
                if not rlen:
                    continue
                ph = "r"
            if kind not in out and f.check(addr, ph, t, rng):
                out[kind] = f
        return out or None

    def _conflict_overlap(self, addr: int, start: int, task: Any) -> None:
        info = {"kind": "overlap", "addr": addr, "t_ns": start, "busy_until": self.busy_until,
                "task": getattr(task, "name", task)}
        self.conflicts.append(info)
        if self.kernel is not None:
            self.kernel.report("bus_conflict",
                               f"{self.name}: transaction to 0x{addr:02X} started while the bus "
                               f"was busy until {self.busy_until} ns (locks bypassed)",
                               bus=self.name, addr=addr, t_ns=start)

    def _conflict_interleave(self, addr: int, owner: Any, task: Any, t: int) -> None:
        key = ("interleave", addr, id(owner), id(task))
        info = {"kind": "interleave", "addr": addr, "t_ns": t,
                "pointer_task": getattr(owner, "name", owner), "task": getattr(task, "name", task)}
        self.conflicts.append(info)
        if key in self._reported:
            return
        self._reported.add(key)
        if self.kernel is not None:
            self.kernel.report("bus_conflict",
                               f"{self.name}: read of 0x{addr:02X} by {info['task']} continues "
                               f"the register pointer set by {info['pointer_task']} "
                               "(bus lock bypassed)",
                               bus=self.name, addr=addr, t_ns=t)

    def _event(self, kind: str, **fields: Any) -> None:
        if self.kernel is not None:
            self.kernel.event(kind, bus=self.name, **fields)

    # ---- power and stuck-bus state ----------------------------------------------------------
    def _activate(self, t: int) -> None:
        for f in list(self._timed):
            if f.at_ns is not None and f.at_ns <= t:
                self._timed.remove(f)
                self._fire_timed(f, f.at_ns)
        if self._restores:
            due = [r for r in self._restores if r[0] <= t]
            for r in due:
                self._restores.remove(r)
                self._power_on(r[1], r[0])

    def _fire_timed(self, f: F.Fault, t: int) -> None:
        f.fired += 1
        f.fired_at_ns.append(t)
        if f.kind == F.SDA_STUCK:
            if self._stuck is None:
                self._stuck = _Stuck(f.addr, f.clocks, t, f.duration_ns)
                self._event("i2c_sda_stuck", addr=f.addr, clocks=f.clocks)
        else:
            dur = f.duration_ns
            if dur is None and f.until_ns is not None:
                dur = f.until_ns - t
            self._power_off(f.addr, t, dur)

    def _schedule_timed(self, f: F.Fault) -> None:
        k = self.kernel
        if k is None or not hasattr(k, "call_at"):
            return

        def run() -> None:
            if f in self._timed:
                self._timed.remove(f)
                self._fire_timed(f, f.at_ns or 0)

        k.call_at(max(f.at_ns or 0, k.now_ns), run)

    def _schedule_restore(self, t_on: int, addr: int) -> None:
        k = self.kernel
        if k is None or not hasattr(k, "call_at"):
            return

        def run() -> None:
            if (t_on, addr) in self._restores:
                self._restores.remove((t_on, addr))
                self._power_on(addr, t_on)

        k.call_at(max(t_on, k.now_ns), run)

    def _power_off(self, addr: int | None, t: int, duration_ns: int | None) -> None:
        dev = self.devices.get(addr) if addr is not None else None
        if dev is None:
            return
        dev.set_power(False, t)
        self._event("i2c_power", addr=addr, on=False)
        if duration_ns is not None:
            self._restores.append((t + duration_ns, addr))  # type: ignore[arg-type]
            self._schedule_restore(t + duration_ns, addr)  # type: ignore[arg-type]

    def _power_on(self, addr: int, t: int) -> None:
        dev = self.devices.get(addr)
        if dev is not None:
            dev.set_power(True, t)
            self._event("i2c_power", addr=addr, on=True)

    def _sda_driver(self) -> int | None:
        k = self.kernel
        if self._timed and k is not None:
            self._activate(k.now_ns)
        if self._stuck is not None and k is not None:
            self._release_if_over(k.now_ns)
        return 0 if self._stuck is not None else None

    def _on_scl(self, pin: int, level: int, t_ns: int) -> None:
        if self._timed:
            self._activate(t_ns)
        prev, self._scl_level = self._scl_level, 1 if level else 0
        st = self._stuck
        if st is None or not level or prev:
            return
        st.clocks_left -= 1
        if st.clocks_left <= 0:
            self._release(t_ns)

    def _release_if_over(self, t_ns: int) -> None:
        """A stuck SDA with a duration lets go by itself once that time is over."""
        st = self._stuck
        if st is not None and st.until_ns is not None and t_ns >= st.until_ns:
            self._release(st.until_ns)

    def _release(self, t_ns: int) -> None:
        if self._stuck is not None:
            self._event("i2c_sda_released", addr=self._stuck.addr, t_ns=t_ns)
        self._stuck = None

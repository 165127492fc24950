"""SPI bus: peripherals selected by their chip-select pin, byte-exchange timing, mode checks.

The ESP32-S3's general-purpose SPI controller (FSPI, "SPI2") as arduino-esp32's HAL drives it:
``SPI.transfer(byte)`` programs the data register and the bit length, starts the transaction
and polls its ``usr`` bit until the byte is out (``spiTransferByteNL``). So a transfer costs the
calling task **CPU time**, not an I/O wait: the core is busy for the wire time plus the HAL's
register programming. Timing model, per ``transfer`` call of ``n`` bytes:

    ns = HAL_OVERHEAD_NS + n * 8 * 1e9 / clock_hz

``HAL_OVERHEAD_NS`` = 1 us: about 240 cycles at 240 MHz for the register writes and the poll
loop's exit of one polled transfer (an estimate; arduino-esp32's HAL does about a dozen
peripheral register accesses per call, each several APB cycles). The clock is the one the
transaction asked for, rounded down to what the controller can divide from its 80 MHz APB
clock (80 MHz / n, as ``spiFrequencyToClockDiv`` picks), so 2 MHz stays 2 MHz and 3 MHz becomes
2.67 MHz.

Chip select is a GPIO the driver toggles with ``digitalWrite`` (the PMW3901 and SD libraries do
it themselves): the bus listens on each attached device's CS pin, so a device sees select and
deselect at their virtual times and a byte while it is selected. Two devices selected at once
and a transfer in a mode or above a clock the selected device does not take are reported
(``k.report("spi_conflict" / "spi_config", ...)``) and the byte is lost (MISO reads 0xFF, the
line's pull-up). Every transfer goes to ``k.event("spi", ...)`` for the trace.

On the XIAO ESP32-S3 the default SPI pins are SCK GPIO7, MISO GPIO8, MOSI GPIO9 (D8/D9/D10),
the same pins RobotConfig gives the buzzer and the two servos: the bus cannot be used together
with them (the firmware never starts it: firmware-tasks.md section 8).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

APB_HZ = 80_000_000
HAL_OVERHEAD_NS = 1_000
DEFAULT_SCK, DEFAULT_MISO, DEFAULT_MOSI = 7, 8, 9   # XIAO ESP32-S3 SCK/MISO/MOSI (D8/D9/D10)
MISO_IDLE = 0xFF


def controller_clock_hz(requested_hz: int) -> int:
    """The clock the controller really runs for a requested one: APB / n, not above the ask."""
    if requested_hz <= 0:
        raise ValueError(f"SPI clock must be positive, not {requested_hz}")
    if requested_hz >= APB_HZ:
        return APB_HZ
    div = -(-APB_HZ // requested_hz)  # the smallest divider that does not exceed the request
    return APB_HZ // div


class SPIDevice:
    """Base of a peripheral on the bus: its CS pin, mode, top clock and byte hooks."""

    name = "spi-device"
    mode = 0          # SPI mode the chip samples in (CPOL/CPHA)
    max_hz = 10_000_000

    def __init__(self, cs_pin: int) -> None:
        self.cs_pin = cs_pin
        self.kernel: Any = None
        self.selected = False

    def attach(self, kernel: Any) -> None:
        """Bind to a kernel."""
        self.kernel = kernel

    def select(self, t_ns: int) -> None:
        """CS went low: a new frame starts."""

    def deselect(self, t_ns: int) -> None:
        """CS went high: the frame ends."""

    def exchange(self, mosi: int, t_start_ns: int, t_end_ns: int) -> int:
        """One byte clocked from ``t_start_ns`` to ``t_end_ns``: take MOSI, return MISO."""
        return MISO_IDLE


@dataclass(frozen=True)
class SPIRecord:
    """One transfer as recorded for tests: start, CS pin (None: nothing selected), bytes."""

    t_ns: int
    cs_pin: int | None
    mosi: bytes
    miso: bytes
    dur_ns: int


class SPIBus:
    """One SPI controller's bus: devices by CS pin, timing, checks and the record."""

    def __init__(self, name: str = "spi2", *, sck: int = DEFAULT_SCK, miso: int = DEFAULT_MISO,
                 mosi: int = DEFAULT_MOSI, overhead_ns: int = HAL_OVERHEAD_NS) -> None:
        self.name = name
        self.sck, self.miso, self.mosi = sck, miso, mosi
        self.overhead_ns = overhead_ns
        self.devices: dict[int, SPIDevice] = {}
        self.kernel: Any = None
        self.record = False
        self.log: list[SPIRecord] = []
        self.n_transfers = 0
        self.busy_ns = 0

    def attach_device(self, dev: SPIDevice) -> SPIDevice:
        """Connect a peripheral on its CS pin."""
        if dev.cs_pin in self.devices and self.devices[dev.cs_pin] is not dev:
            raise ValueError(f"CS pin {dev.cs_pin} already taken on {self.name}")
        if dev.cs_pin in (self.sck, self.miso, self.mosi):
            raise ValueError(f"CS pin {dev.cs_pin} is one of {self.name}'s data pins")
        self.devices[dev.cs_pin] = dev
        if self.kernel is not None:
            self._wire(dev)
        return dev

    def attach(self, kernel: Any) -> None:
        """Bind to a kernel: listen on every device's CS pin (idempotent)."""
        if self.kernel is kernel:
            return
        self.kernel = kernel
        for dev in self.devices.values():
            self._wire(dev)

    def _wire(self, dev: SPIDevice) -> None:
        dev.attach(self.kernel)
        self.kernel.pins.add_listener(dev.cs_pin, self._on_cs)

    def _on_cs(self, pin: int, level: int, t_ns: int) -> None:
        dev = self.devices[pin]
        if not level and not dev.selected:
            dev.selected = True
            dev.select(t_ns)
        elif level and dev.selected:
            dev.selected = False
            dev.deselect(t_ns)

    # ---- transfers ------------------------------------------------------------------------
    def transfer_ns(self, nbytes: int, clock_hz: int) -> int:
        """CPU time of one polled transfer of ``nbytes`` at the controller's clock."""
        return self.overhead_ns + (nbytes * 8 * 1_000_000_000 + clock_hz - 1) // clock_hz

    def transfer(self, data: bytes, clock_hz: int, mode: int, now_ns: int,
                 task: Any = None) -> tuple[bytes, int]:
        """Clock ``data`` out starting at ``now_ns``; returns (MISO bytes, ns of CPU)."""
        clock = controller_clock_hz(clock_hz)
        dur = self.transfer_ns(len(data), clock)
        self.n_transfers += 1
        self.busy_ns += dur
        sel = [d for d in self.devices.values() if d.selected]
        k = self.kernel
        dev = sel[0] if len(sel) == 1 else None
        if len(sel) > 1 and k is not None:
            k.report("spi_conflict", f"{self.name}: {len(sel)} devices selected at once (CS "
                     f"pins {sorted(d.cs_pin for d in sel)}): MISO is driven by both",
                     severity="error", pins=[d.cs_pin for d in sel])
        if dev is not None and (mode != dev.mode or clock > dev.max_hz):
            if k is not None:
                k.report("spi_config", f"{self.name}: {dev.name} on CS {dev.cs_pin} takes mode "
                         f"{dev.mode} up to {dev.max_hz} Hz; the transfer used mode {mode} at "
                         f"{clock} Hz", severity="error", pin=dev.cs_pin)
            dev = None
        out = bytearray()
        byte_ns = (8 * 1_000_000_000) // clock
        t = now_ns + self.overhead_ns
        for b in data:
            out.append(dev.exchange(b, t, t + byte_ns) if dev is not None else MISO_IDLE)
            t += byte_ns
        miso = bytes(out)
        if self.record:
            self.log.append(SPIRecord(now_ns, None if dev is None else dev.cs_pin, bytes(data),
                                      miso, dur))
        if k is not None and k.wants_events:
            k.event("spi", bus=self.name, cs=None if dev is None else dev.cs_pin,
                    nbytes=len(data), dur_ns=dur)
        return miso, dur

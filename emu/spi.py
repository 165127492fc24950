"""Arduino ``SPI`` (SPIClass) with arduino-esp32 semantics over the emulated SPI bus.

What the library does, and this does:

* ``begin(sck, miso, mosi, ss)``: the default pins are the board's (XIAO ESP32-S3: 7/8/9); a
  second begin while started does nothing. The bus lock (a FreeRTOS mutex, ``paramLock``) is
  created on first begin.
* ``beginTransaction(SPISettings(clock, bitOrder, dataMode))`` takes the lock
  (portMAX_DELAY) and applies the settings; ``endTransaction`` gives it.
* ``transfer(byte)`` / ``transfer16`` / ``transfer(buf)``: a polled exchange; the calling task
  **burns CPU** for the byte time plus the HAL's register work (devices.spi_bus), as
  ``spiTransferByteNL`` spins on the controller. Outside a transaction the settings of the last
  one (or begin's defaults: 1 MHz, mode 0) apply.
* Chip select is the caller's GPIO (``digitalWrite``), as the PMW3901 and SD libraries do it.

Per-boot state lives in ``k.locals`` (an ``esp_restart`` gives a fresh SPI); the bus is
``k.hw["spi2"]`` (devices.spi_bus.SPIBus).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from emu import freertos as _rt
from emu.kernel import current_kernel

SPI_MODE0, SPI_MODE1, SPI_MODE2, SPI_MODE3 = 0, 1, 2, 3
MSBFIRST, LSBFIRST = 1, 0
DEFAULT_CLOCK_HZ = 1_000_000
BUS_KEY = "spi2"


@dataclass(frozen=True)
class SPISettings:
    """Clock, bit order and data mode of one transaction."""

    clock: int = DEFAULT_CLOCK_HZ
    bitOrder: int = MSBFIRST
    dataMode: int = SPI_MODE0

    def __post_init__(self) -> None:
        if self.clock <= 0:
            raise ValueError(f"SPISettings clock must be positive, not {self.clock}")
        if self.dataMode not in (SPI_MODE0, SPI_MODE1, SPI_MODE2, SPI_MODE3):
            raise ValueError(f"SPISettings dataMode must be SPI_MODE0..3, not {self.dataMode}")
        if self.bitOrder not in (MSBFIRST, LSBFIRST):
            raise ValueError(f"SPISettings bitOrder must be MSBFIRST or LSBFIRST, not "
                             f"{self.bitOrder}")


class _SPIState:
    __slots__ = ("bus", "initialized", "lock", "settings", "in_transaction", "pins")

    def __init__(self) -> None:
        self.bus: Any = None
        self.initialized = False
        self.lock: Any = None
        self.settings = SPISettings()
        self.in_transaction = False
        self.pins = (-1, -1, -1, -1)


def _reverse(b: int) -> int:
    return int(f"{b:08b}"[::-1], 2)


class SPIClass:
    """arduino-esp32 ``SPIClass`` (controller mode, polled transfers)."""

    def __init__(self, bus_key: str = BUS_KEY) -> None:
        self._key = f"spi:{bus_key}"
        self._hw = bus_key

    def _st(self) -> _SPIState:
        k = current_kernel()
        st = k.locals.get(self._key)
        if st is None:
            st = k.locals[self._key] = _SPIState()
        return st

    def begin(self, sck: int = -1, miso: int = -1, mosi: int = -1, ss: int = -1) -> bool:
        """Start the controller on the given pins (defaults: the bus's)."""
        k = current_kernel()
        st = self._st()
        if st.initialized:
            return True
        bus = k.hw.get(self._hw)
        if bus is None:
            k.event("spi_log", bus=self._hw, msg=f"no bus {self._hw} in k.hw")
            return False
        if st.lock is None:
            st.lock = _rt.xSemaphoreCreateMutex()
            st.lock.name = "SPI.paramLock"
        bus.attach(k)
        st.bus = bus
        st.pins = (bus.sck if sck < 0 else sck, bus.miso if miso < 0 else miso,
                   bus.mosi if mosi < 0 else mosi, ss)
        st.initialized = True
        if st.pins[:3] != (bus.sck, bus.miso, bus.mosi):
            k.event("spi_log", bus=self._hw, msg=f"pins {st.pins[:3]} are not the bus's "
                    f"{(bus.sck, bus.miso, bus.mosi)}: nothing will answer")
            st.bus = None
        return True

    def end(self) -> None:
        """Stop the controller."""
        self._st().initialized = False

    def beginTransaction(self, settings: SPISettings) -> None:
        """Take the bus lock and apply ``settings``."""
        st = self._st()
        if st.lock is not None:
            _rt.xSemaphoreTake(st.lock, _rt.portMAX_DELAY)
        st.settings = settings
        st.in_transaction = True

    def endTransaction(self) -> None:
        """Give the bus lock."""
        st = self._st()
        if st.in_transaction:
            st.in_transaction = False
            if st.lock is not None:
                _rt.xSemaphoreGive(st.lock)

    def setFrequency(self, freq: int) -> None:
        st = self._st()
        st.settings = SPISettings(freq, st.settings.bitOrder, st.settings.dataMode)

    def setDataMode(self, mode: int) -> None:
        st = self._st()
        st.settings = SPISettings(st.settings.clock, st.settings.bitOrder, mode)

    def setBitOrder(self, order: int) -> None:
        st = self._st()
        st.settings = SPISettings(st.settings.clock, order, st.settings.dataMode)

    def _exchange(self, data: bytes) -> bytes:
        k = current_kernel()
        st = self._st()
        if not st.initialized:
            return bytes(len(data))  # the controller is off: nothing is clocked
        s = st.settings
        lsb = s.bitOrder == LSBFIRST
        wire = bytes(_reverse(b) for b in data) if lsb else bytes(data)
        if st.bus is None:
            miso, ns = b"\xff" * len(data), (len(data) * 8 * 1_000_000_000) // s.clock
        else:
            miso, ns = st.bus.transfer(wire, s.clock, s.dataMode, k.now_ns, k.current_task)
        k.cpu_ns(ns)
        return bytes(_reverse(b) for b in miso) if lsb else miso

    def transfer(self, data: int | bytes | bytearray) -> int | bytes:
        """Exchange one byte (returns the byte read) or a buffer (returns the bytes read)."""
        if isinstance(data, int):
            if not 0 <= data <= 0xFF:
                raise ValueError(f"SPI.transfer(byte) takes 0..255, not {data}")
            return self._exchange(bytes([data]))[0]
        return self._exchange(bytes(data))

    def transfer16(self, data: int) -> int:
        """Exchange a 16-bit word, most significant byte first (MSBFIRST)."""
        r = self._exchange(bytes([(data >> 8) & 0xFF, data & 0xFF]))
        return (r[0] << 8) | r[1]

    def write(self, data: int) -> None:
        self._exchange(bytes([data & 0xFF]))

    def writeBytes(self, data: bytes) -> None:
        self._exchange(bytes(data))


SPI = SPIClass()

__all__ = ["LSBFIRST", "MSBFIRST", "SPI", "SPIClass", "SPISettings", "SPI_MODE0", "SPI_MODE1",
           "SPI_MODE2", "SPI_MODE3"]

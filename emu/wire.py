"""Arduino `Wire` (TwoWire) with arduino-esp32 2.x/3.x semantics over the emulated I2C bus.

What the real library does, and this does:

* `begin(sda, scl, frequency)`: a second begin while started is a no-op returning true; the
  per-object HAL lock (a FreeRTOS mutex) is created on first begin; frequency 0 means 100 kHz.
* `beginTransmission` takes the lock (portMAX_DELAY); `endTransmission(true)` runs the write
  (one ESP-IDF transaction), then gives the lock. `endTransmission(false)` transmits nothing and
  keeps the lock: the following `requestFrom` from the same task does write + repeated START +
  read as one transaction and then gives it (a `beginTransmission` in between logs
  "Unfinished Repeated Start transaction" and clears it).
* Return codes: 0 ok, 2 address NACK, 3 data NACK, 4 other error, 5 timeout. (The ESP-IDF
  driver itself reports every NACK as ESP_FAIL, i.e. 2; `TwoWire(esp_idf_codes=True)` does that.)
* `requestFrom` returns the number of bytes received: 0 on any error (the IDF read is
  all-or-nothing); `available`/`read` (-1 when empty) serve the receive buffer.
* tx/rx buffers of 128 bytes (I2C_BUFFER_LENGTH); `write` returns how many bytes fitted.
* The calling task blocks for the transaction's bus time (`k.block_ns`); other tasks on its core
  run meanwhile. The Wire timeout (`setTimeOut`, default 50 ms) bounds a transaction.

Per-boot state lives in `k.locals`, so an `esp_restart` gives a fresh Wire; the bus is
`k.hw["i2c<n>"]` (devices.i2c_bus.I2CBus).
"""

from __future__ import annotations

from typing import Any

from emu import freertos as _rt
from emu import kernel as _kernel_mod
from emu.kernel import current_kernel, portMAX_DELAY

I2C_BUFFER_LENGTH = 128
DEFAULT_SDA = 5          # XIAO ESP32-S3 variant pins
DEFAULT_SCL = 6
DEFAULT_FREQ = 100_000
DEFAULT_TIMEOUT_MS = 50


class _WireState:
    __slots__ = ("sda", "scl", "freq", "timeout_ms", "initialized", "lock", "tx_addr", "tx",
                 "rx", "rx_idx", "non_stop", "non_stop_task", "bus", "k", "connected")

    def __init__(self, k: Any) -> None:
        self.k = k
        self.connected = False
        self.sda = -1
        self.scl = -1
        self.freq = DEFAULT_FREQ
        self.timeout_ms = DEFAULT_TIMEOUT_MS
        self.initialized = False
        self.lock: Any = None
        self.tx_addr = 0
        self.tx = bytearray()
        self.rx = b""
        self.rx_idx = 0
        self.non_stop = False
        self.non_stop_task: Any = None
        self.bus: Any = None


class TwoWire:
    """arduino-esp32 `TwoWire` for controller (master) mode."""

    def __init__(self, bus_num: int = 0, *, hal_locks: bool = True,
                 esp_idf_codes: bool = False) -> None:
        self.bus_num = bus_num
        self.hal_locks = hal_locks
        self.esp_idf_codes = esp_idf_codes
        self._key = f"wire{bus_num}"
        self._hw = f"i2c{bus_num}"
        self._loc: dict[str, Any] | None = None
        self._cached: _WireState | None = None

    # ---- state ----------------------------------------------------------------------------
    # Every Wire call starts here (the per-transaction ones inline it): the common case is a
    # module-global read and one identity test; the lookup and creation are in _st_slow (at
    # the end of the class, which keeps the HAL lock's creation site, and name, unchanged).
    def _st(self) -> _WireState:
        """This boot's state."""
        k = _kernel_mod._current
        if k is not None and k.locals is self._loc:
            return self._cached  # type: ignore[return-value]
        return self._st_slow()

    def _log(self, msg: str) -> None:
        current_kernel().event("wire_log", bus=self._hw, msg=msg)

    @property
    def bus(self) -> Any:
        """The emulated bus behind this Wire (k.hw["i2cN"])."""
        return current_kernel().hw.get(self._hw)

    # ---- setup ----------------------------------------------------------------------------
    def begin(self, sda: int = -1, scl: int = -1, frequency: int = 0) -> bool:
        """Start the controller on the given pins (defaults: the board's SDA/SCL)."""
        k = current_kernel()
        st = self._st()
        if st.initialized:
            self._log("Bus already started in Master Mode.")
            return True
        bus = k.hw.get(self._hw)
        if bus is None:
            self._log(f"no bus {self._hw} in k.hw")
            return False
        if self.hal_locks and st.lock is None:
            st.lock = _rt.xSemaphoreCreateMutex()
            # TwoWire::lock of arduino-esp32, named as a firmware developer knows it
            st.lock.name = f"{'Wire' if self.bus_num == 0 else f'Wire{self.bus_num}'}.lock (HAL)"
        bus.attach(k)
        st.bus = bus
        st.sda = DEFAULT_SDA if sda < 0 else sda
        st.scl = DEFAULT_SCL if scl < 0 else scl
        st.freq = frequency or DEFAULT_FREQ
        st.initialized = True
        st.connected = (st.sda, st.scl) == (bus.sda_pin, bus.scl_pin)
        if not st.connected:
            self._log(f"pins SDA {st.sda}/SCL {st.scl} are not the bus's "
                      f"{bus.sda_pin}/{bus.scl_pin}: nothing will answer")
        return True

    def end(self) -> bool:
        """Stop the controller (the lock survives, as in arduino-esp32)."""
        st = self._st()
        if st.lock is not None and _rt.xSemaphoreTake(st.lock, _rt.portMAX_DELAY) != _rt.pdTRUE:
            return False
        st.initialized = False
        if st.lock is not None:
            _rt.xSemaphoreGive(st.lock)
        return True

    def setPins(self, sda: int, scl: int) -> bool:
        """Choose pins before begin()."""
        st = self._st()
        if st.initialized:
            self._log("bus already initialized. change pins only when not.")
            return False
        st.sda, st.scl = sda, scl
        return True

    def setClock(self, frequency: int) -> bool:
        """SCL frequency in Hz."""
        st = self._st()
        st.freq = int(frequency)
        return st.initialized

    def getClock(self) -> int:
        """SCL frequency in Hz."""
        return self._st().freq

    def setTimeOut(self, timeOutMillis: int) -> None:
        """Per-transaction timeout in ms (uint16)."""
        self._st().timeout_ms = int(timeOutMillis) & 0xFFFF

    def getTimeOut(self) -> int:
        """Per-transaction timeout in ms."""
        return self._st().timeout_ms

    # ---- controller writes -------------------------------------------------------------------
    def beginTransmission(self, address: int) -> None:
        """Take the HAL lock and start filling the tx buffer for `address`."""
        k = _kernel_mod._current
        st = self._cached if k is not None and k.locals is self._loc else self._st_slow()
        if self.hal_locks:
            if st.non_stop and st.non_stop_task is st.k.current_task:
                self._log("Unfinished Repeated Start transaction! Expected requestFrom, not "
                          "beginTransmission! Clearing...")
                _rt.xSemaphoreGive(st.lock)
            lock = st.lock
            if lock is None or not lock.take(portMAX_DELAY):  # xSemaphoreTake
                self._log("could not acquire lock")
                return
        st.non_stop = False
        st.tx_addr = address
        st.tx = bytearray()

    def write(self, data: int | bytes | bytearray | memoryview | list[int]) -> int:
        """Append a byte or a buffer to the tx buffer; returns how many bytes fitted."""
        k = _kernel_mod._current
        st = self._cached if k is not None and k.locals is self._loc else self._st_slow()
        tx = st.tx
        room = I2C_BUFFER_LENGTH - len(tx)
        if isinstance(data, int):
            if room <= 0:
                return 0
            tx.append(data & 0xFF)
            return 1
        n = len(data)
        if n <= room:
            tx += data
            return n
        if room > 0:
            tx += bytes(data[:room])
        return max(room, 0)

    def endTransmission(self, sendStop: bool = True) -> int:
        """Send the buffered write (or, with sendStop false, hold it for requestFrom)."""
        k = _kernel_mod._current
        st = self._cached if k is not None and k.locals is self._loc else self._st_slow()
        if not sendStop:
            st.non_stop = True
            st.non_stop_task = st.k.current_task if self.hal_locks else None
            return 0
        code = self._transfer(st, st.tx_addr, bytes(st.tx), 0)[0]
        if self.hal_locks and st.lock is not None:
            st.lock.give()  # xSemaphoreGive
        return code

    # ---- controller reads --------------------------------------------------------------------
    def requestFrom(self, address: int, quantity: int, sendStop: bool = True) -> int:
        """Read `quantity` bytes (after a held write: as one write-read); returns bytes received."""
        k = _kernel_mod._current
        st = self._cached if k is not None and k.locals is self._loc else self._st_slow()
        size = quantity if type(quantity) is int else int(quantity)
        if size > I2C_BUFFER_LENGTH:
            self._log(f"requestFrom: {size} bytes > buffer {I2C_BUFFER_LENGTH}")
            size = I2C_BUFFER_LENGTH
        hal_locks = self.hal_locks
        if hal_locks:
            held = st.non_stop and st.non_stop_task is st.k.current_task
            if not held:
                lock = st.lock
                if lock is None or not lock.take(portMAX_DELAY):  # xSemaphoreTake
                    self._log("could not acquire lock")
                    return 0
        else:
            held = st.non_stop
        if held:
            if address != st.tx_addr:
                self._log(f"Unfinished Repeated Start transaction! Expected address do not "
                          f"match! {address} != {st.tx_addr}")
            code, data = self._transfer(st, address, bytes(st.tx), size)
        else:
            code, data = self._transfer(st, address, None, size)
        st.non_stop = False
        if code:
            data = b""
        st.rx = data
        st.rx_idx = 0
        if hal_locks and st.lock is not None:
            st.lock.give()  # xSemaphoreGive
        return len(data)

    def available(self) -> int:
        """Bytes left in the receive buffer."""
        k = _kernel_mod._current
        st = self._cached if k is not None and k.locals is self._loc else self._st_slow()
        return len(st.rx) - st.rx_idx

    def read(self) -> int:
        """Next received byte, or -1."""
        k = _kernel_mod._current
        st = self._cached if k is not None and k.locals is self._loc else self._st_slow()
        i = st.rx_idx
        rx = st.rx
        if i < len(rx):
            st.rx_idx = i + 1
            return rx[i]
        return -1

    def peek(self) -> int:
        """Next received byte without consuming it, or -1."""
        st = self._st()
        return st.rx[st.rx_idx] if st.rx_idx < len(st.rx) else -1

    def readBytes(self, n: int) -> bytes:
        """Up to n received bytes (Stream::readBytes without the wait)."""
        k = _kernel_mod._current
        st = self._cached if k is not None and k.locals is self._loc else self._st_slow()
        i = st.rx_idx
        out = st.rx[i:i + n]
        st.rx_idx = i + len(out)
        return out if type(out) is bytes else bytes(out)

    def flush(self) -> None:
        """Drop both buffers."""
        st = self._st()
        st.rx = b""
        st.rx_idx = 0
        st.tx = bytearray()

    # ---- the transaction ---------------------------------------------------------------------
    def _transfer(self, st: _WireState, address: int, wdata: bytes | None,
                  rlen: int) -> tuple[int, bytes]:
        k = st.k
        bus = st.bus
        if not st.initialized or bus is None:
            self._log("bus is not initialized")
            return 2, b""                         # the HAL's ESP_FAIL
        bus.freq_hz = st.freq
        if not st.connected:
            bits = 11
            k.block_ns(bus.overhead_ns + bus.bits_ns(bits), "i2c", bus)
            return 2, b""
        code, data, ns = bus.transfer(address & 0x7F, wdata, rlen, k.now_ns,
                                      st.timeout_ms * 1_000_000, k.current_task)
        if ns > 0:
            k.block_ns(ns, "i2c", bus)
        if code == 3 and self.esp_idf_codes:
            code = 2
        return code, data

    def _st_slow(self) -> _WireState:
        """The state of this boot (created on first use), cached for :meth:`_st`."""
        k = current_kernel()
        loc = k.locals
        st = loc.get(self._key)
        if st is None:
            st = loc[self._key] = _WireState(k)
        self._loc, self._cached = loc, st
        return st


Wire = TwoWire(0)
Wire1 = TwoWire(1)

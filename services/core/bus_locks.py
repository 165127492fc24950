"""BusLocks.hpp: the global I2C mutex `g_i2cMutex` and the I2C_LOCK / I2C_UNLOCK helpers.

`g_i2cMutex` is a C global (main.cpp:97): zero at boot, (re)created by setup's I2C start, read
by the helpers on every call without synchronisation (H11). Here it lives per boot in the
kernel's ``locals`` as an instrumented cell, so an ``esp_restart`` starts with a null handle and
the race detectors see each read; ``bus_locks.g_i2cMutex`` reads it like the global. A null
handle means "no locking": I2C_LOCK returns true and I2C_UNLOCK does nothing, as in C.

`I2CBusLock` is the drivers' `BusLock` bound to the global (it reads the handle at each call);
`LockingWire` is a Wire that takes the mutex around each transaction (fix h2 for the ToF task).
"""

from __future__ import annotations

from typing import Any

from emu.arduino import Wire
from emu.freertos import (
    pdMS_TO_TICKS,
    pdTRUE,
    portMAX_DELAY,
    vQueueAddToRegistry,
    vSemaphoreDelete,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
)
from emu.kernel import current_kernel
from emu.shared import Shared
from services.drivers.bus_lock import BusLock

MUTEX_NAME = "g_i2cMutex"
_KEY = "g_i2cMutex"


def _cell() -> Shared[Any]:
    loc = current_kernel().locals
    c = loc.get(_KEY)
    if c is None:
        c = loc[_KEY] = Shared(MUTEX_NAME, None)
    return c


def i2c_mutex() -> Any:
    """The current value of `g_i2cMutex` (None before setup creates it, or after a delete)."""
    return _cell().get()


def create_i2c_mutex() -> Any:
    """startI2C_'s last step: delete any existing mutex, create a new one, store it."""
    c = _cell()
    old = c.get()
    if old is not None:
        vSemaphoreDelete(old)
        c.set(None)
    m = xSemaphoreCreateMutex()
    vQueueAddToRegistry(m, MUTEX_NAME)
    c.set(m)
    return m


def delete_i2c_mutex() -> None:
    """stopI2C_'s end: delete the mutex and null the handle (helpers stop locking)."""
    c = _cell()
    old = c.get()
    if old is not None:
        vSemaphoreDelete(old)
        c.set(None)


def I2C_LOCK(timeout_ms: int | None = None) -> bool:
    """Take `g_i2cMutex` within ``timeout_ms`` (None: wait forever); true if there is no mutex."""
    m = i2c_mutex()
    if m is None:
        return True
    ticks = portMAX_DELAY if timeout_ms is None else pdMS_TO_TICKS(timeout_ms)
    return xSemaphoreTake(m, ticks) == pdTRUE


def I2C_UNLOCK() -> None:
    """Give `g_i2cMutex` (nothing if the handle is null)."""
    m = i2c_mutex()
    if m is not None:
        xSemaphoreGive(m)


class I2CBusLock(BusLock):
    """The drivers' BusLock over the global: each lock()/unlock() reads `g_i2cMutex` anew."""

    def __init__(self) -> None:
        super().__init__(None)

    @property  # type: ignore[override]
    def handle(self) -> Any:
        """The global's current value (what the C helpers read at each call)."""
        return i2c_mutex()

    @handle.setter
    def handle(self, _value: Any) -> None:
        pass  # the handle is the global; BusLock.__init__'s assignment is ignored

    def lock(self, timeout_ms: int | None = None) -> bool:
        """I2C_LOCK(timeout_ms)."""
        return I2C_LOCK(timeout_ms)

    def unlock(self) -> None:
        """I2C_UNLOCK()."""
        I2C_UNLOCK()


TIMEOUT_CODE = 5  # Wire's endTransmission code for a timeout


class LockingWire:
    """A Wire that holds `g_i2cMutex` only for each transaction (fix h2).

    beginTransmission takes the mutex (``timeout_ms``), endTransmission(true) gives it;
    endTransmission(false) keeps it for the requestFrom that completes the write-read, which
    gives it; a lone requestFrom takes and gives it itself. On a lock timeout the transaction is
    not run (endTransmission returns 5, requestFrom 0 with the receive buffer emptied).
    """

    def __init__(self, wire: Any = Wire, timeout_ms: int = 60) -> None:
        self._wire = wire
        self.timeout_ms = timeout_ms
        self._held = False      # mutex held across a repeated START
        self._failed = False    # the current write's lock timed out
        self.lock_timeouts = 0

    def __getattr__(self, name: str) -> Any:
        return getattr(self._wire, name)

    def beginTransmission(self, address: int) -> None:
        """Lock (unless a repeated START already holds it), then start the write."""
        if not self._held:
            if not I2C_LOCK(self.timeout_ms):
                self._failed = True
                self.lock_timeouts += 1
                return
            self._held = True
        self._failed = False
        self._wire.beginTransmission(address)

    def write(self, data: Any) -> int:
        """Buffer bytes (none while the lock failed)."""
        return 0 if self._failed else self._wire.write(data)

    def endTransmission(self, sendStop: bool = True) -> int:
        """Send; give the mutex after a STOP, keep it for a repeated START."""
        if self._failed:
            self._failed = False
            return TIMEOUT_CODE
        code = self._wire.endTransmission(sendStop)
        if sendStop:
            self._release()
        return code

    def requestFrom(self, address: int, quantity: int, sendStop: bool = True) -> int:
        """Read (completing a held write-read, or locking around a lone read)."""
        if not self._held:
            if not I2C_LOCK(self.timeout_ms):
                self.lock_timeouts += 1
                self._wire.flush()
                return 0
            self._held = True
        try:
            return self._wire.requestFrom(address, quantity, sendStop)
        finally:
            self._release()

    def _release(self) -> None:
        if self._held:
            self._held = False
            I2C_UNLOCK()


def __getattr__(name: str) -> Any:
    if name == "g_i2cMutex":
        try:
            return i2c_mutex()
        except RuntimeError:
            return None  # outside a kernel run: no boot, a null handle
    raise AttributeError(name)

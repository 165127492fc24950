"""The Arduino-ESP32 core API: time, GPIO, Serial, Wire, and the loop task.

``from emu.arduino import *`` in port code. ``arduino_main(setup, loop)`` gives an ``app_main``
that starts ``loopTask`` (core 1, priority 1, 8192 bytes) calling ``setup()`` once and then
``loop()`` for ever, as arduino-esp32's ``app_main`` does.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable
from typing import Any

from emu import freertos as _rt
from emu import kernel as _kernel
from emu.gpio import (
    CHANGE,
    FALLING,
    HIGH,
    INPUT,
    INPUT_PULLDOWN,
    INPUT_PULLUP,
    LOW,
    OUTPUT,
    OUTPUT_OPEN_DRAIN,
    RISING,
)
from emu.kernel import current_kernel

ARDUINO_RUNNING_CORE = 1
ARDUINO_LOOP_STACK_SIZE = 8192
ADC_MAX_MV = 3100


# ``_kernel._current or current_kernel()``: the running kernel without a call on the hot paths
# (current_kernel only raises when none is running)


def millis() -> int:
    """Milliseconds since boot (esp_timer based: µs-accurate, not tick-quantised)."""
    k = _kernel._current or current_kernel()
    return (k.now_ns - k.boot_ns) // 1_000_000  # k.uptime_ns without the property call


def micros() -> int:
    k = _kernel._current or current_kernel()
    return (k.now_ns - k.boot_ns) // 1_000  # k.uptime_ns


def delay(ms: int) -> None:
    """A blocking sleep: ``vTaskDelay(ms / portTICK_PERIOD_MS)``."""
    _rt.vTaskDelay(int(ms) // _rt.portTICK_PERIOD_MS)


def delayMicroseconds(us: int) -> None:
    """A busy-wait on the µs clock: costs core time, does not yield (preemption still counts)."""
    k = current_kernel()
    k.sched_point()
    k.cpu_ns(int(us) * 1000, deadline=True)


def yield_() -> None:
    """Arduino's ``yield()``."""
    _rt.taskYIELD()


def pinMode(pin: int, mode: int) -> None:
    current_kernel().pins.pin_mode(pin, mode)


def digitalWrite(pin: int, val: int) -> None:
    (_kernel._current or current_kernel()).pins.write(pin, val)


def digitalRead(pin: int) -> int:
    return (_kernel._current or current_kernel()).pins.read(pin)


def analogRead(pin: int) -> int:
    return (_kernel._current or current_kernel()).pins.analog_read(pin)


def analogReadMilliVolts(pin: int) -> int:
    return analogRead(pin) * ADC_MAX_MV // 4095


def attachInterrupt(pin: int, handler: Callable[[], None], mode: int) -> None:
    """Attach a GPIO interrupt; it runs as an ISR on the core that attached it."""
    k = current_kernel()
    a = k.actor
    k.pins.attach_interrupt(pin, handler, mode, a.core if a is not None else 1)


def detachInterrupt(pin: int) -> None:
    current_kernel().pins.detach_interrupt(pin)


def digitalPinToInterrupt(pin: int) -> int:
    return pin


class HardwareSerial:
    """``Serial``: output lines are recorded with their virtual time; input can be fed in."""

    def _buf(self) -> list[str]:
        k = current_kernel()
        b = k.locals.get("serial_out")
        if b is None:
            b = k.locals["serial_out"] = []
        return b

    def begin(self, baud: int = 115200, *args: Any) -> None:
        current_kernel().locals["serial_baud"] = baud

    def end(self) -> None:
        pass

    def print(self, *values: Any) -> int:
        text = "".join(_fmt(v) for v in values)
        buf = self._buf()
        parts = text.split("\n")
        buf.append(parts[0])
        if len(parts) > 1:
            k = current_kernel()
            k.serial_write_line("".join(buf).rstrip("\r"))
            for mid in parts[1:-1]:
                k.serial_write_line(mid.rstrip("\r"))
            buf.clear()
            if parts[-1]:
                buf.append(parts[-1])
        k = _kernel._current or current_kernel()
        if "hwcdc" in k.hw:  # the USB-CDC TX buffer's cost (emu/hwcdc.py)
            from emu.hwcdc import hwcdc_write
            hwcdc_write(k, len(text.encode("utf-8", "surrogateescape")))
        return len(text)

    def println(self, *values: Any) -> int:
        return self.print(*values, "\r\n")

    def printf(self, fmt: str, *args: Any) -> int:
        from emu.c_printf import c_format  # C printf semantics (%lu, %u of -1, %02X, ...)
        return self.print(c_format(fmt, *args))

    def write(self, data: Any) -> int:
        if isinstance(data, int):
            data = bytes([data])
        return self.print(bytes(data).decode("latin-1"))

    def flush(self) -> None:
        pass

    def available(self) -> int:
        return len((_kernel._current or current_kernel()).serial_in)

    def read(self) -> int:
        q = current_kernel().serial_in
        return q.popleft() if q else -1

    def peek(self) -> int:
        q = current_kernel().serial_in
        return q[0] if q else -1

    def __bool__(self) -> bool:
        return True


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.2f}"
    if isinstance(v, bool):
        return "1" if v else "0"
    return str(v)


Serial = HardwareSerial()


def feed_serial(k: Any, data: bytes | str, at_ms: float | None = None) -> None:
    """Make ``data`` arrive on Serial's input (now, or at ``at_ms``)."""
    raw = data.encode() if isinstance(data, str) else bytes(data)

    def arrive() -> None:
        k.serial_in.extend(raw)
    if at_ms is None:
        arrive()
    else:
        k.call_at(int(at_ms * 1e6), arrive, waker=True)


def arduino_main(setup: Callable[[], None], loop: Callable[[], None]) -> Callable[[], None]:
    """An ``app_main`` that runs ``setup()`` then ``loop()`` for ever in ``loopTask``."""

    def loop_task(_arg: Any) -> None:
        setup()
        while True:
            loop()

    def app_main() -> None:
        _rt.xTaskCreatePinnedToCore(loop_task, "loopTask", ARDUINO_LOOP_STACK_SIZE, None, 1,
                                    None, ARDUINO_RUNNING_CORE)

    return app_main


def __getattr__(name: str) -> Any:
    if name == "Wire":
        from emu.wire import Wire
        return Wire
    raise AttributeError(name)


__all__ = [
    "millis", "micros", "delay", "delayMicroseconds", "yield_", "pinMode", "digitalWrite",
    "digitalRead", "analogRead", "analogReadMilliVolts", "attachInterrupt", "detachInterrupt",
    "digitalPinToInterrupt", "Serial", "HIGH", "LOW", "INPUT", "OUTPUT", "INPUT_PULLUP",
    "INPUT_PULLDOWN", "OUTPUT_OPEN_DRAIN", "RISING", "FALLING", "CHANGE", "arduino_main",
    "feed_serial", "HardwareSerial",
]
if importlib.util.find_spec("emu.wire") is not None:  # Wire is a lazy attribute (no cycle)
    __all__.append("Wire")

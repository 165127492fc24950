"""arduino-esp32's LEDC API (esp32-hal-ledc, core 3.x): ledcAttach, ledcWrite, ledcChangeFrequency.

Pin-based: ``ledcAttach(pin, freq, bits)`` takes the lowest free channel; channels pair up on a
timer (channel n on timer n // 2, as the core assigns them), so two pins attached at the same
frequency share it and a frequency change moves both. The channel bookkeeping is RAM of the
running boot (``kernel.locals``); the peripheral (``kernel.hw["ledc"]``, emu/ledc.py) is
reset at the first LEDC call of a boot, as a chip reset resets it. Each call charges the CPU
time of its register writes (estimates at 240 MHz, `LEDC_COSTS_US`).
"""

from __future__ import annotations

from emu.board import board_device
from emu.freertos import cpu_us
from emu.kernel import current_kernel
from emu.ledc import LEDC, N_CHANNELS

LEDC_COSTS_US: dict[str, float] = {
    "attach": 25.0,  # periph enable, timer config (divider search), channel, GPIO matrix
    "change_frequency": 12.0,  # ledc_timer_config: divider search and timer registers
    "write": 3.0,  # ledc_set_duty + ledc_update_duty: two register writes behind a spinlock
    "detach": 6.0,  # channel stop and GPIO matrix release
}
"""CPU microseconds per call (estimates: instruction counts of the ESP-IDF driver paths)."""


def ledc_peripheral() -> LEDC:
    """This chip's LEDC, reset at the first LEDC call of each boot."""
    k = current_kernel()
    dev = board_device("ledc", lambda k: LEDC().attach(k))
    if "esp32-hal-ledc" not in k.locals:
        dev.reset()  # the chip reset put every timer and channel back to power-on
        k.locals["esp32-hal-ledc"] = {}
    return dev


def _pins() -> dict[int, int]:
    ledc_peripheral()
    return current_kernel().locals["esp32-hal-ledc"]


def _charge(what: str) -> None:
    k = current_kernel()
    if k.current_task is not None:
        cpu_us(LEDC_COSTS_US[what])


def ledcAttach(pin: int, freq: int, resolution: int) -> bool:
    """Attach ``pin`` to the lowest free channel at ``freq`` Hz, ``resolution`` bits, duty 0."""
    pins = _pins()
    dev = ledc_peripheral()
    _charge("attach")
    if pin in pins:
        ledcDetach(pin)
    used = set(pins.values())
    channel = next((c for c in range(N_CHANNELS) if c not in used), None)
    if channel is None:
        return False
    timer = channel // 2
    if not dev.config_timer(timer, int(freq), int(resolution)):
        return False
    dev.config_channel(channel, pin, timer, 0)
    pins[pin] = channel
    return True


def ledcWrite(pin: int, duty: int) -> bool:
    """Set the duty (counter ticks) of an attached pin; False if ``pin`` is not attached."""
    pins = _pins()
    _charge("write")
    channel = pins.get(pin)
    if channel is None:
        return False
    ledc_peripheral().set_duty(channel, int(duty))
    return True


def ledcChangeFrequency(pin: int, freq: int, resolution: int) -> int:
    """Re-program the pin's timer; the frequency set, or 0 if the peripheral rejects it."""
    pins = _pins()
    _charge("change_frequency")
    channel = pins.get(pin)
    if channel is None:
        return 0
    dev = ledc_peripheral()
    timer = dev.channels[channel].timer
    if not dev.config_timer(timer, int(freq), int(resolution)):
        return 0
    return int(freq)


def ledcWriteTone(pin: int, freq: int) -> int:
    """A 50 % square wave at ``freq`` (0: silence); the frequency set, or 0."""
    if freq == 0:
        ledcWrite(pin, 0)
        return 0
    channel = _pins().get(pin)
    if channel is None:
        return 0
    dev = ledc_peripheral()
    bits = dev.timers[dev.channels[channel].timer].resolution
    got = ledcChangeFrequency(pin, freq, bits)
    if got:
        ledcWrite(pin, (1 << bits) // 2)
    return got


def ledcRead(pin: int) -> int:
    """The duty last written to ``pin`` (0 if not attached)."""
    channel = _pins().get(pin)
    return 0 if channel is None else ledc_peripheral().channels[channel].duty


def ledcReadFreq(pin: int) -> int:
    """The timer frequency of ``pin`` (0 if not attached)."""
    channel = _pins().get(pin)
    if channel is None:
        return 0
    dev = ledc_peripheral()
    return dev.timers[dev.channels[channel].timer].freq_hz


def ledcDetach(pin: int) -> bool:
    """Release the pin's channel (its output stops)."""
    pins = _pins()
    _charge("detach")
    channel = pins.pop(pin, None)
    if channel is None:
        return False
    dev = ledc_peripheral()
    dev.config_channel(channel, None, dev.channels[channel].timer, 0)
    return True


def ledc_channel_of(pin: int) -> int | None:
    """Emulator view: the channel the running boot attached ``pin`` to."""
    return _pins().get(pin)


__all__ = ["LEDC_COSTS_US", "ledcAttach", "ledcChangeFrequency", "ledcDetach", "ledcRead",
           "ledcReadFreq", "ledcWrite", "ledcWriteTone", "ledc_channel_of", "ledc_peripheral"]

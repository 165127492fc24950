"""arduino-esp32's RMT API (esp32-hal-rmt, core 3.x), TX only: rmtInit and a blocking rmtWrite.

``rmtWrite(pin, symbols, n, timeout)`` sets the transmission up (CPU time), then the calling
task waits, blocked, for the symbols' wire time (its core runs other tasks meanwhile) and the
receiver on the pin gets the stream. The peripheral is ``kernel.hw["rmt"]`` (emu/rmt.py),
reset at the first RMT call of each boot; the channel bookkeeping is the boot's RAM.
"""

from __future__ import annotations

from collections.abc import Sequence

from emu.board import board_device
from emu.freertos import cpu_us
from emu.kernel import current_kernel
from emu.rmt import RMT, Symbol

RMT_RX_MODE, RMT_TX_MODE = 0, 1
RMT_MEM_NUM_BLOCKS_1 = 1
RMT_SYMBOLS_PER_BLOCK = 48
RMT_WAIT_FOR_EVER = 0xFFFFFFFF
RMT_COSTS_US: dict[str, float] = {
    "init": 40.0,  # rmt_new_tx_channel, copy encoder, enable: allocation and register set-up
    "write": 12.0,  # rmt_transmit: queue the transaction, load the symbols, start, arm the ISR
}
"""CPU microseconds per call (estimates of the ESP-IDF RMT driver paths at 240 MHz)."""


def rmt_peripheral() -> RMT:
    """This chip's RMT, reset at the first RMT call of each boot."""
    k = current_kernel()
    dev = board_device("rmt", lambda k: RMT().attach(k))
    if "esp32-hal-rmt" not in k.locals:
        dev.reset()
        k.locals["esp32-hal-rmt"] = True
    return dev


def _charge(what: str) -> None:
    if current_kernel().current_task is not None:
        cpu_us(RMT_COSTS_US[what])


def rmtInit(pin: int, channel_direction: int, memsize: int, frequency_Hz: int) -> bool:
    """A TX channel on ``pin`` with ``frequency_Hz`` ticks (RX is not emulated)."""
    if channel_direction != RMT_TX_MODE:
        raise ValueError(f"rmtInit(pin {pin}): only RMT_TX_MODE is emulated")
    dev = rmt_peripheral()
    _charge("init")
    return dev.init_channel(pin, int(frequency_Hz))


def rmtWrite(pin: int, data: Sequence[Symbol], num_rmt_symbols: int, timeout_ms: int) -> bool:
    """Send ``num_rmt_symbols`` symbols on ``pin``'s channel and wait until they are out."""
    dev = rmt_peripheral()
    if pin not in dev.channels:
        return False
    symbols = tuple(data[:num_rmt_symbols])
    _charge("write")
    k = current_kernel()
    start = k.now_ns
    wire = dev.wire_time_ns(pin, symbols)
    if k.current_task is not None:
        k.block_ns(wire, "rmt", dev)
    dev.transmitted(pin, symbols, start)
    return True


__all__ = ["RMT_COSTS_US", "RMT_MEM_NUM_BLOCKS_1", "RMT_RX_MODE", "RMT_SYMBOLS_PER_BLOCK",
           "RMT_TX_MODE", "RMT_WAIT_FOR_EVER", "rmtInit", "rmtWrite", "rmt_peripheral"]

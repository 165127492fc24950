"""The running machine's board devices: ``kernel.hw[key]``, made on first use.

A firmware API (the network, the ESP-NOW air, UDP, the AppleMIDI host, LEDC, RMT) finds its
device in the kernel's hardware registry; an assembly may put one there first (with its own
wiring), and a bare program gets a default one the first time it calls the API.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

from emu.kernel import current_kernel

T = TypeVar("T")


def board_device(key: str, make: Callable[[Any], T]) -> T:
    """``kernel.hw[key]`` of the running kernel, or ``make(kernel)`` stored there first."""
    k = current_kernel()
    dev = k.hw.get(key)
    if dev is None:
        dev = k.hw[key] = make(k)
    return dev

"""SDCardDriver: the optional SD card mount (SDCardDriver.cpp:8-19), with its three lines.

serial-log.md: ``[SD] Mount failed`` when SD.begin fails (an empty slot: the default),
``[SD] No card attached`` when it mounts but the card type is CARD_NONE, else
``[SD] Mounted OK (%llu MB)`` with the card size in MiB. The firmware never calls it; the seed
profiles mount it at boot when ``log_to_sd=1`` (services/main.py), the only config key that
names the card. The slot is ``k.hw["sdcard"]`` (devices/sd_card.py; none: an empty slot). Which
pins the driver uses is not in the spec, so no pin is claimed.
"""

from __future__ import annotations

from typing import Any

from devices.sd_card import CARD_NONE, SdCard
from emu.arduino import Serial, delay
from emu.kernel import current_kernel
from services.util.c_printf import serial_printf


class SDCardDriver:
    """Mount once; `mounted()` says whether it worked."""

    def __init__(self) -> None:
        self.mounted_ = False
        self.size_mb_ = 0

    def begin(self) -> bool:
        """SD.begin, the card type and size checks, and the driver's line."""
        slot: Any = current_kernel().hw.get("sdcard") or SdCard()
        delay(slot.mount_ms())  # the library's SPI bring-up waits (estimate)
        if not slot.begin():
            Serial.println("[SD] Mount failed")
            return False
        if slot.type() == CARD_NONE:
            Serial.println("[SD] No card attached")
            return False
        self.size_mb_ = slot.size_bytes() // (1024 * 1024)
        serial_printf("[SD] Mounted OK (%llu MB)\n", self.size_mb_)
        self.mounted_ = True
        return True

    def mounted(self) -> bool:
        """The card is mounted."""
        return self.mounted_

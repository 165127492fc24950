"""A microSD card in the board's slot, as the Arduino SD library's mount sees it.

The firmware only mounts the card and asks for its type and size (SDCardDriver.cpp:8-19), so
the model is what those calls observe: whether a card answers the SPI-mode bring-up, its type
and capacity, and how long the library's mount takes. Times are estimates (not in the spec):
a card's SPI-mode init (CMD0, CMD8, the ACMD41 loop at 400 kHz, CSD read) plus the FAT mount,
typically a few tens of ms; with no card the library gives up after its CMD0 retries.
"""

from __future__ import annotations

from dataclasses import dataclass

CARD_NONE, CARD_MMC, CARD_SD, CARD_SDHC = 0, 1, 2, 3  # sdcard_type_t
MOUNT_MS = 40  # estimate: SPI-mode init of an SDHC card and the FAT mount
NO_CARD_MS = 5  # estimate: CMD0 retries without an answer


@dataclass
class SdCard:
    """The slot: a card (``inserted``) of ``size_mb`` MiB, or an empty slot."""

    inserted: bool = False
    size_mb: int = 4096
    card_type: int = CARD_SDHC
    mounts: int = 0

    def mount_ms(self) -> int:
        """How long SD.begin takes on this slot."""
        return MOUNT_MS if self.inserted else NO_CARD_MS

    def begin(self) -> bool:
        """SD.begin: true when a card answered and its FAT volume mounted."""
        if self.inserted:
            self.mounts += 1
        return self.inserted

    def type(self) -> int:
        """SD.cardType: CARD_NONE for an empty slot."""
        return self.card_type if self.inserted else CARD_NONE

    def size_bytes(self) -> int:
        """SD.cardSize in bytes (0 without a card)."""
        return self.size_mb * 1024 * 1024 if self.inserted else 0


__all__ = ["CARD_NONE", "CARD_SDHC", "SdCard"]

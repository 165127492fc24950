"""The typed "ignored" result every decoder returns instead of raising."""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum


class RejectReason(Enum):
    """Why a frame was ignored (the firmware drops all of these silently)."""

    BAD_TYPE = "bad_type"  # not bytes or str
    EMPTY = "empty"
    FRAGMENTED = "fragmented"  # FIN clear
    CONTINUATION = "continuation"  # continuation frame
    NOT_FIRST_PIECE = "not_first_piece"  # later TCP piece of a split frame
    BAD_LENGTH = "bad_length"
    BAD_MAGIC = "bad_magic"
    SHORT = "short"  # a known magic with too short a body
    BAD_VERSION = "bad_version"
    WRONG_DEVICE = "wrong_device"
    UNKNOWN_TYPE = "unknown_type"
    UNRECOGNISED_TEXT = "unrecognised_text"
    BAD_JSON = "bad_json"
    INTERNAL = "internal"  # a decoder bug caught at the boundary (tests assert it never occurs)


@dataclass(frozen=True)
class Rejected:
    """A frame that is ignored, with the reason and a human-readable detail."""

    reason: RejectReason
    detail: str = ""

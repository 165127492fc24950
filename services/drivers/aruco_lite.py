"""The tag detector AprilTagService drives: ArucoLite's role, played by pupil-apriltags.

ArucoLite 2.0.2 (svc-vision.md section 5.3): tag16h5, at most 8 markers, exact code match (no
bit-error correction), no decimation, corners TL, TR, BR, BL in the tag's own order. Here the
AprilTag reference detector finds the quads (quad_decimate 1, no blur); only detections with
hamming 0 are kept, ids 0..29 (tag16h5 has 30 codes), the first 8. Its corners come bottom-left,
bottom-right, top-right, top-left and are reordered. The detector's C teardown frees the family
after the detector (pupil-apriltags 1.0.4's __del__ does it the other way round, a heap
use-after-free), so `ArucoLite.free` destroys them in the right order. The markers of the last
frame are kept: an identical frame (a still robot, the world's cached render) gets them without
running the detector again on the host (the detector is deterministic; the firmware's CPU time
is charged by the caller either way).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from pupil_apriltags import Detector

FAMILY = "tag16h5"
MAX_MARKERS = 8
CODES = 30


@dataclass(frozen=True)
class Marker:
    """One detected marker: id and corners TL, TR, BR, BL (pixels, corner origin)."""

    id: int
    corners: tuple[tuple[float, float], ...]


class SafeDetector(Detector):
    """pupil-apriltags' Detector with the detector freed before its family (also what the
    world's tests and benchmarks detect with)."""

    def __del__(self) -> None:
        ptr, self.tag_detector_ptr = self.tag_detector_ptr, None
        if ptr is None:
            return
        self.libc.apriltag_detector_destroy.restype = None
        self.libc.apriltag_detector_destroy(ptr)
        for family, tf in self.tag_families.items():
            destroy = getattr(self.libc, f"{family}_destroy")
            destroy.restype = None
            destroy(tf)


def make_detector() -> SafeDetector:
    """A tag16h5 detector with ArucoLite's settings: no decimation, no blur."""
    return SafeDetector(families=FAMILY, quad_decimate=1.0, quad_sigma=0.0)


class ArucoLite:
    """Detector instance (the firmware allocates ~25 KB of PSRAM for it on activation)."""

    def __init__(self) -> None:
        self._det: SafeDetector | None = make_detector()
        self._last: tuple[bytes, list[Marker]] | None = None
        self.runs = 0

    def detect(self, gray: bytes, width: int, height: int) -> list[Marker]:
        """Markers in a grayscale frame, at most 8, exact code matches only."""
        if self._det is None:
            raise RuntimeError("ArucoLite: detect on a freed detector")
        last = self._last
        if last is not None and last[0] == gray:
            return list(last[1])
        self.runs += 1
        img = np.frombuffer(gray, np.uint8).reshape(height, width)
        out: list[Marker] = []
        for d in self._det.detect(img):
            if d.hamming != 0 or not 0 <= d.tag_id < CODES:
                continue
            bl, br, tr, tl = (tuple(map(float, c)) for c in d.corners)
            out.append(Marker(int(d.tag_id), (tl, tr, br, bl)))
            if len(out) >= MAX_MARKERS:
                break
        self._last = (bytes(gray), out)
        return list(out)

    def free(self) -> None:
        """Release the detector."""
        self._det = None

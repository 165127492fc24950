"""A tag16h5 detector (pupil-apriltags) that is safe to destroy, for tests and benchmarks.

pupil-apriltags 1.0.4's `Detector.__del__` frees the tag family before the detector, whose
teardown then writes into the freed family (a use-after-free that corrupts the heap and aborts a
later, unrelated allocation). `make_detector()` returns a subclass that tears down in the right
order. `corners_tl_tr_br_bl` reorders pupil-apriltags' corners (bottom-left, bottom-right,
top-right, top-left) into the firmware's order (svc-vision.md §5.3).
"""

from __future__ import annotations

import numpy as np
from pupil_apriltags import Detection, Detector


class SafeDetector(Detector):
    """pupil-apriltags' Detector with a teardown that frees the detector before its family."""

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


def make_detector(quad_decimate: float = 1.0) -> SafeDetector:
    """A tag16h5 detector without decimation (the firmware's detector uses none)."""
    return SafeDetector(families="tag16h5", quad_decimate=quad_decimate)


def corners_tl_tr_br_bl(detection: Detection) -> np.ndarray:
    """(4, 2) corners in the firmware's order: top-left, top-right, bottom-right, bottom-left."""
    bl, br, tr, tl = np.asarray(detection.corners, float)
    return np.array([tl, tr, br, bl])

"""BlobService and ContourService: the two grayscale CV consumers' per-frame image work.

svc-vision.md sections 6.1 and 6.2. Both are selected with `{"cv":"blob"|"contour"}`; on
activation they allocate their PSRAM work buffers (`[Blob] ready`, `[Contour] ready`), free them
on deactivation, and process every frame on `cam` (core 0, priority 1) with their CPU time
charged (services/costs.py). Their results fill the on-robot script caches only (16 blobs; the
edge count and angle): in Wi-Fi mode nothing reaches a host. The buffers are plain data shared
by the caller of setConsumer and `cam`, as the AprilTag detector is (H1): a free while a frame
is being processed is reported as a use-after-free.

Blob: Otsu over the 256-bin histogram (threshold 128 if no split has a between-class variance
above zero), foreground strictly brighter; 4-connected components; statistics for at most the
first 64 components in raster order of their first pixel (further ones are skipped); components
under 9 px dropped; the first 16 kept, sorted by area, largest first (equal areas keep their
order: a stable sort, where the firmware's sort is not documented). Contour: 3x3 Sobel on
interior pixels, |gx| + |gy| > 40 is an edge (255), border 0; the count; the dominant angle
atan2(sum |gy|, sum |gx|) over edge pixels in degrees (0 without edges). The image work is
numpy/OpenCV on the host; it computes the same integers as the firmware's loops (the sums are
exact), and the float results (Otsu's variances, aspect, angle) in double precision.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from emu.arduino import Serial
from emu.kernel import current_kernel
from emu.shared import Shared
from services.costs import cost

WIDTH, HEIGHT = 160, 120
MAX_ROOTS = 64
MIN_AREA = 9
MAX_BLOBS = 16
OTSU_START = 128
EDGE_MAG = 40
BLOB_BUFFERS = 19200 + 3 * 19200 * 4  # the binary image and three int arrays (bytes)
CONTOUR_BUFFERS = 2 * 19200  # the edge map and a work copy (bytes)


@dataclass(frozen=True)
class Blob:
    """One component: integer centroid, area, inclusive bounding box, width/height aspect."""

    cx: int
    cy: int
    area: int
    x0: int
    y0: int
    x1: int
    y1: int
    aspect: float


def otsu_threshold(gray: np.ndarray) -> int:
    """Otsu's threshold over the 256-bin histogram; OTSU_START if no split beats zero."""
    hist = np.bincount(gray.ravel(), minlength=256).tolist()
    total = sum(hist)
    sum_all = sum(i * h for i, h in enumerate(hist))
    best_t, best_var = OTSU_START, 0.0
    w_b = 0
    sum_b = 0
    for t in range(256):
        w_b += hist[t]
        if w_b == 0:
            continue
        w_f = total - w_b
        if w_f == 0:
            break
        sum_b += t * hist[t]
        m_b = sum_b / w_b
        m_f = (sum_all - sum_b) / w_f
        var = w_b * w_f * (m_b - m_f) ** 2
        if var > best_var:
            best_var, best_t = var, t
    return best_t


def find_blobs(gray: np.ndarray, threshold: int | None = None) -> list[Blob]:
    """The blobs of a grayscale image (section 6.1, steps 1-5)."""
    t = otsu_threshold(gray) if threshold is None else threshold
    fg = (gray > t).astype(np.uint8)
    n, labels = cv2.connectedComponents(fg, connectivity=4, ltype=cv2.CV_32S)
    if n <= 1:
        return []
    flat = labels.ravel()
    ids, first = np.unique(flat, return_index=True)  # first pixel of each label, raster order
    keep = ids != 0
    ids, first = ids[keep], first[keep]
    order = ids[np.argsort(first, kind="stable")][:MAX_ROOTS]  # slots: first-pixel order
    w = gray.shape[1]
    ys, xs = np.divmod(np.arange(flat.size), w)
    on = flat != 0
    lab, xs, ys = flat[on], xs[on], ys[on]
    area = np.bincount(lab, minlength=n)
    sx = np.bincount(lab, xs, minlength=n)
    sy = np.bincount(lab, ys, minlength=n)
    x0 = np.full(n, w, np.int64)
    y0 = np.full(n, gray.shape[0], np.int64)
    x1 = np.full(n, -1, np.int64)
    y1 = np.full(n, -1, np.int64)
    np.minimum.at(x0, lab, xs)
    np.minimum.at(y0, lab, ys)
    np.maximum.at(x1, lab, xs)
    np.maximum.at(y1, lab, ys)
    blobs: list[Blob] = []
    for i in order.tolist():
        a = int(area[i])
        if a < MIN_AREA:
            continue
        bx0, by0, bx1, by1 = int(x0[i]), int(y0[i]), int(x1[i]), int(y1[i])
        blobs.append(Blob(int(sx[i]) // a, int(sy[i]) // a, a, bx0, by0, bx1, by1,
                          (bx1 - bx0 + 1) / (by1 - by0 + 1)))
        if len(blobs) >= MAX_BLOBS:
            break
    blobs.sort(key=lambda b: -b.area)
    return blobs


def sobel_edges(gray: np.ndarray) -> tuple[np.ndarray, int, float]:
    """(edge map, edge count, dominant angle in degrees) of a grayscale image (section 6.2)."""
    g = gray.astype(np.int32)
    tl, tc, tr = g[:-2, :-2], g[:-2, 1:-1], g[:-2, 2:]
    ml, mr = g[1:-1, :-2], g[1:-1, 2:]
    bl, bc, br = g[2:, :-2], g[2:, 1:-1], g[2:, 2:]
    gx = np.abs((tr + 2 * mr + br) - (tl + 2 * ml + bl))
    gy = np.abs((bl + 2 * bc + br) - (tl + 2 * tc + tr))
    edge = (gx + gy) > EDGE_MAG
    out = np.zeros(gray.shape, np.uint8)
    out[1:-1, 1:-1][edge] = 255
    count = int(edge.sum())
    if not count:
        return out, 0, 0.0
    return out, count, math.degrees(math.atan2(int(gy[edge].sum()), int(gx[edge].sum())))


class _BufferedConsumer:
    """What Blob and Contour share: the mode, the PSRAM buffers, the H1 check, the callback."""

    NAME = ""
    LOG = ""
    COST = ""
    BUFFER_BYTES = 0

    def __init__(self) -> None:
        self.buffers_: Shared[bytearray | None] = Shared(f"{self.LOG}Service.buffers_", None)
        self.callback: Callable[..., None] | None = None
        self.frames = 0
        self.use_after_free = 0

    def camera_mode(self) -> tuple[str, str]:
        """Grayscale QQVGA."""
        return ("GRAYSCALE", "QQVGA")

    def set_callback(self, cb: Callable[..., None] | None) -> None:
        """The results callback, called on `cam` for every processed frame."""
        self.callback = cb

    def on_activate(self) -> None:
        """Allocate the work buffers in PSRAM."""
        if self.buffers_.get() is None:
            self.buffers_.set(bytearray(self.BUFFER_BYTES))
        Serial.println(f"[{self.LOG}] ready")

    def on_deactivate(self) -> None:
        """Free the work buffers."""
        self.buffers_.set(None)

    def _frame(self, fb: Any) -> np.ndarray | None:
        """The frame as an array after the CPU time, or None (no buffers, or freed: H1)."""
        if self.buffers_.get() is None:
            return None
        cost(self.COST)
        if self.buffers_.get() is None:  # freed by onDeactivate while this frame ran (H1)
            self.use_after_free += 1
            current_kernel().report(
                "use-after-free", f"{self.LOG}Service::onFrame is using the work buffers that "
                "onDeactivate freed meanwhile (CameraService::setConsumer pointer swap, "
                "firmware-locking.md H1)", severity="error")
            return None
        self.frames += 1
        return np.frombuffer(fb.buf, np.uint8).reshape(fb.height, fb.width)


class BlobService(_BufferedConsumer):
    """The blob consumer (BlobService.h): the last frame's blobs in the script cache."""

    NAME, LOG, COST, BUFFER_BYTES = "blob", "Blob", "blob.frame", BLOB_BUFFERS

    def __init__(self) -> None:
        super().__init__()
        self.cache: list[Blob] = []

    def on_frame(self, fb: Any) -> None:
        """Threshold, label, measure, keep 16, call back (also with none)."""
        img = self._frame(fb)
        if img is None:
            return
        blobs = find_blobs(img)
        self.cache = blobs[:MAX_BLOBS]
        if self.callback is not None:
            self.callback(blobs)


class ContourService(_BufferedConsumer):
    """The contour consumer (ContourService.h): edge count and angle in the script cache."""

    NAME, LOG, COST, BUFFER_BYTES = "contour", "Contour", "contour.frame", CONTOUR_BUFFERS

    def __init__(self) -> None:
        super().__init__()
        self.edge_count = 0
        self.angle_deg = 0.0
        self.edges: np.ndarray | None = None

    def on_frame(self, fb: Any) -> None:
        """Sobel, threshold, count and angle, call back."""
        img = self._frame(fb)
        if img is None:
            return
        self.edges, self.edge_count, self.angle_deg = sobel_edges(img)
        if self.callback is not None:
            self.callback(self.edges, self.edge_count, self.angle_deg)

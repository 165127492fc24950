"""BlobService and ContourService (svc-vision.md 6.1, 6.2): the image work against plain-loop
references written from the spec, hand-computed cases, and the services on a kernel rig (the
ready lines, CPU time, callbacks, H1's use-after-free)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from emu import Kernel
from emu.arduino import millis
from emu.freertos import vTaskDelay, vTaskDelete, xTaskCreatePinnedToCore
from services.costs import COSTS
from services.cv_blob_contour import (
    MAX_BLOBS,
    MIN_AREA,
    OTSU_START,
    Blob,
    BlobService,
    ContourService,
    find_blobs,
    otsu_threshold,
    sobel_edges,
)
from services.cv_consumers import InertConsumer, make_consumer
from tests.services.kernel_call import in_kernel
from world.world import World


@dataclass
class FB:
    buf: bytes
    width: int = 160
    height: int = 120


# ---- references: the spec's loops, literally ---------------------------------------------------

def ref_blobs(img: np.ndarray, t: int) -> list[Blob]:
    """Union-find over left and upper neighbours; stats for the first 64 roots in raster order."""
    h, w = img.shape
    fg = (img > t).tolist()
    parent = list(range(h * w))

    def find(a: int) -> int:
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        return a

    for y in range(h):
        for x in range(w):
            if not fg[y][x]:
                continue
            i = y * w + x
            for j, ok in ((i - 1, x > 0 and fg[y][x - 1]), (i - w, y > 0 and fg[y - 1][x])):
                if ok:
                    a, b = find(i), find(j)
                    if a != b:
                        parent[max(a, b)] = min(a, b)
    slots: dict[int, list[int]] = {}
    for y in range(h):
        for x in range(w):
            if not fg[y][x]:
                continue
            r = find(y * w + x)
            if r not in slots:
                if len(slots) >= 64:
                    continue
                slots[r] = [0, 0, 0, x, y, x, y]
            s = slots[r]
            s[0] += 1
            s[1] += x
            s[2] += y
            s[3], s[4], s[5], s[6] = min(s[3], x), min(s[4], y), max(s[5], x), max(s[6], y)
    out = []
    for a, sx, sy, x0, y0, x1, y1 in slots.values():
        if a >= 9 and len(out) < 16:
            out.append(Blob(sx // a, sy // a, a, x0, y0, x1, y1, (x1 - x0 + 1) / (y1 - y0 + 1)))
    return sorted(out, key=lambda b: -b.area)


def ref_sobel(img: np.ndarray) -> tuple[np.ndarray, int, float]:
    h, w = img.shape
    p = img.astype(int).tolist()
    out = np.zeros((h, w), np.uint8)
    n = sx = sy = 0
    for y in range(1, h - 1):
        for x in range(1, w - 1):
            gx = (p[y - 1][x + 1] + 2 * p[y][x + 1] + p[y + 1][x + 1]
                  - p[y - 1][x - 1] - 2 * p[y][x - 1] - p[y + 1][x - 1])
            gy = (p[y + 1][x - 1] + 2 * p[y + 1][x] + p[y + 1][x + 1]
                  - p[y - 1][x - 1] - 2 * p[y - 1][x] - p[y - 1][x + 1])
            if abs(gx) + abs(gy) > 40:
                out[y, x] = 255
                n += 1
                sx += abs(gx)
                sy += abs(gy)
    return out, n, math.degrees(math.atan2(sy, sx)) if n else 0.0


images = st.integers(4, 24).flatmap(lambda w: st.integers(4, 18).flatmap(
    lambda h: arrays(np.uint8, (h, w), elements=st.sampled_from([0, 30, 90, 160, 250]),
                     fill=st.nothing())))  # every pixel drawn (no mostly-constant arrays)


@given(images, st.sampled_from([None, 0, 89, 200]))
def test_blobs_match_the_spec_loops(img: np.ndarray, t: int | None) -> None:
    thr = otsu_threshold(img) if t is None else t
    assert find_blobs(img, t) == ref_blobs(img, thr)


@given(images)
def test_sobel_matches_the_spec_loops(img: np.ndarray) -> None:
    edges, n, ang = sobel_edges(img)
    ref_edges, ref_n, ref_ang = ref_sobel(img)
    assert np.array_equal(edges, ref_edges) and n == ref_n and ang == ref_ang


def test_blobs_and_edges_on_seeded_random_frames() -> None:
    """Full 160x120 frames of random levels at three densities, against the references."""
    rng = np.random.default_rng(15)
    for p in (0.3, 0.5, 0.7):
        for _ in range(3):
            img = np.where(rng.random((120, 160)) < p, rng.integers(100, 256, (120, 160)),
                           rng.integers(0, 100, (120, 160))).astype(np.uint8)
            assert find_blobs(img) == ref_blobs(img, otsu_threshold(img))
            e, n, a = sobel_edges(img)
            re, rn, ra = ref_sobel(img)
            assert np.array_equal(e, re) and (n, a) == (rn, ra)


# ---- hand-computed cases -------------------------------------------------------------------------

def test_otsu_splits_two_levels_at_the_first_best_and_starts_at_128() -> None:
    img = np.full((10, 10), 50, np.uint8)
    img[:, 5:] = 200
    assert otsu_threshold(img) == 50  # every split in 50..199 is as good: the first wins
    assert otsu_threshold(np.full((4, 4), 77, np.uint8)) == OTSU_START  # no split at all


def test_blob_statistics_and_order() -> None:
    img = np.zeros((120, 160), np.uint8)
    img[10:20, 30:50] = 255   # 200 px, first in raster order
    img[60:90, 5:8] = 255     # 90 px, 3 wide x 30 high
    img[100:103, 100:102] = 255  # 6 px: under MIN_AREA, dropped
    blobs = find_blobs(img)
    assert blobs == [Blob(39, 14, 200, 30, 10, 49, 19, 2.0), Blob(6, 74, 90, 5, 60, 7, 89, 0.1)]


def test_only_the_first_64_components_are_measured_and_16_kept() -> None:
    img = np.zeros((120, 160), np.uint8)
    for i in range(64):  # 64 single pixels first in raster order ...
        img[0, 2 * i] = 255
    img[50:60, 50:60] = 255  # ... so the big square is the 65th: skipped
    assert find_blobs(img, 128) == []
    img[0, :] = 0
    for i in range(20):  # 20 squares of 9 px above it: the first 16 in raster order are kept,
        img[5:8, 4 * i:4 * i + 3] = 255  # the big square (the 21st) is not, though larger
    img[1, 0:8:2] = 255  # 4 specks under MIN_AREA, first in raster order, do not count
    blobs = find_blobs(img, 128)
    assert len(blobs) == MAX_BLOBS and all(b.area == MIN_AREA for b in blobs)
    assert [b.x0 for b in blobs] == [4 * i for i in range(16)]


def test_edges_of_steps_and_their_angle() -> None:
    img = np.zeros((10, 12), np.uint8)
    img[:, 6:] = 100  # a vertical step: |gx| = 400 at columns 5 and 6, gy = 0
    edges, n, ang = sobel_edges(img)
    assert n == 2 * 8 and ang == 0.0 and edges[0].sum() == 0 and edges[:, 0].sum() == 0
    assert set(np.flatnonzero(edges[4])) == {5, 6}
    _, n, ang = sobel_edges(img.T.copy())
    assert n == 2 * 8 and ang == 90.0
    assert sobel_edges(np.full((8, 8), 9, np.uint8))[1:] == (0, 0.0)


# ---- the services ------------------------------------------------------------------------------

def test_make_consumer_gives_the_ported_services() -> None:
    assert isinstance(make_consumer("blob"), BlobService)
    assert isinstance(make_consumer("contour"), ContourService)
    assert isinstance(make_consumer("tinyml"), InertConsumer)
    with pytest.raises(ValueError, match="unknown CV consumer 'nope'"):
        make_consumer("nope")


@pytest.mark.parametrize("cls", [BlobService, ContourService])
def test_service_frames_cost_cpu_and_call_back(cls: type) -> None:
    frame = World.from_default().camera_frame()  # floor, walls and two tags
    got: list[Any] = []

    def body() -> tuple:
        svc = cls()
        svc.set_callback(lambda *a: got.append(a))
        svc.on_frame(FB(frame.tobytes()))  # not active: no buffers, nothing done
        svc.on_activate()
        t0 = millis()
        svc.on_frame(FB(frame.tobytes()))
        dt = millis() - t0
        svc.on_frame(FB(bytes(160 * 120)))  # a black frame: called back with nothing
        return svc, dt
    svc, dt = in_kernel(body)
    c = COSTS[f"{svc.NAME}.frame"]
    assert svc.frames == 2 and len(got) == 2
    assert c.us / 1000 - 1 <= dt <= (c.us + c.jitter_us) / 1000 + 1
    if cls is BlobService:
        assert got[0][0] == find_blobs(frame) and got[0][0] and got[1] == ([],)
        assert svc.cache == []
    else:
        assert got[0][1] == sobel_edges(frame)[1] > 0 and got[1][1:] == (0, 0.0)


@pytest.mark.parametrize("cls", [BlobService, ContourService])
def test_h1_deactivate_during_a_frame_is_a_use_after_free(cls: type) -> None:
    """The caller of setConsumer frees the buffers while cam is inside on_frame (H1)."""
    svc = cls()
    frame = FB(World.from_default().camera_frame().tobytes())

    def cam(_: Any) -> None:
        svc.on_frame(frame)
        vTaskDelete(None)

    def app() -> None:
        svc.on_activate()
        xTaskCreatePinnedToCore(cam, "cam", 8192, None, 1, None, 0)
        vTaskDelay(1)  # cam is inside the frame's CPU time
        svc.on_deactivate()
        vTaskDelete(None)

    k = Kernel(seed=0)
    k.run(app, until_ms=100)
    assert svc.use_after_free == 1 and svc.frames == 0
    assert any(f.kind == "use-after-free" for f in k.findings)
    assert any(f"[{svc.LOG}] ready" in line for line in k.log)

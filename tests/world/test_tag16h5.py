"""The 16h5 code table: family properties and every id verified by pupil-apriltags."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from services.drivers.aruco_lite import SafeDetector, make_detector
from world import tag16h5


@pytest.fixture(scope="module")
def detector() -> SafeDetector:
    return make_detector()


def _hamming(a: int, b: int) -> int:
    return bin(a ^ b).count("1")


def test_thirty_distinct_codes() -> None:
    assert len(tag16h5.CODES) == 30
    assert len(set(tag16h5.CODES)) == 30
    assert all(0 <= c < 1 << 16 for c in tag16h5.CODES)


def test_minimum_hamming_distance_under_rotation() -> None:
    """The family's defining property: distance >= 5 between all codes in all rotations."""
    for a, b in itertools.combinations(tag16h5.CODES, 2):
        assert min(_hamming(a, r) for r in tag16h5.rotations(b)) >= tag16h5.MIN_HAMMING
    for c in tag16h5.CODES:
        assert min(_hamming(c, r) for r in tag16h5.rotations(c)[1:]) >= tag16h5.MIN_HAMMING


def test_cell_layout() -> None:
    cells = tag16h5.cells(0)
    assert cells.shape == (8, 8)
    assert cells[0].all() and cells[-1].all() and cells[:, 0].all() and cells[:, -1].all()
    assert not cells[1, 1:7].any() and not cells[6, 1:7].any()
    assert not cells[1:7, 1].any() and not cells[1:7, 6].any()
    assert tag16h5.code_of_bits(cells[2:6, 2:6]) == tag16h5.CODES[0]


@pytest.mark.parametrize("tag_id", range(30))
def test_every_id_detected_in_every_rotation(detector: SafeDetector, tag_id: int) -> None:
    img = tag16h5.image(tag_id, px_per_cell=10)
    for k in range(4):
        canvas = np.full((160, 160), 255, np.uint8)
        canvas[40:120, 40:120] = np.rot90(img, k)
        found = [(d.tag_id, d.hamming) for d in detector.detect(canvas)]
        assert found == [(tag_id, 0)], f"rotation {k}"

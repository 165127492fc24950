"""AprilTag family 16h5: the 30 code words and the 8x8 cell pattern of each tag.

The table is data written from the family definition (16 data bits, minimum Hamming distance 5
under rotation; bit 15 is the top-left data cell, row-major, 1 = white). Every id is verified by
detection with pupil-apriltags in tests/world/test_tag16h5.py.
"""

from __future__ import annotations

import numpy as np

FAMILY = "tag16h5"
DATA_CELLS = 4  # 4 x 4 data bits
BORDER_CELLS = 6  # data plus the one-cell black border: the square a detector measures
TOTAL_CELLS = 8  # plus the one-cell white border around it
MIN_HAMMING = 5

CODES: tuple[int, ...] = (
    0x231B, 0x2EA5, 0x346A, 0x45B9, 0x79A6, 0x7F6B, 0xB358, 0xE745, 0xFE59, 0x156D,
    0x380B, 0xF0AB, 0x0D84, 0x4736, 0x8C72, 0xAF10, 0x093C, 0x93B4, 0xA503, 0x468F,
    0xE137, 0x5795, 0xDF42, 0x1C1D, 0xE9DC, 0x73AD, 0xAD5F, 0xD530, 0x07CA, 0xAF2E,
)


def data_bits(tag_id: int) -> np.ndarray:
    """4x4 array of the tag's data bits (1 = white), row 0 at the top, as printed."""
    return data_bits_of_code(CODES[tag_id])


def code_of_bits(bits: np.ndarray) -> int:
    """The 16-bit word read row-major, MSB first, from a 4x4 bit array."""
    code = 0
    for b in np.asarray(bits, dtype=np.uint8).ravel():
        code = (code << 1) | int(b)
    return code


def rotations(code: int) -> tuple[int, int, int, int]:
    """The code word read in the four 90-degree rotations of the printed tag."""
    bits = data_bits_of_code(code)
    return tuple(code_of_bits(np.rot90(bits, k)) for k in range(4))  # type: ignore[return-value]


def data_bits_of_code(code: int) -> np.ndarray:
    """4x4 bit array of an arbitrary 16-bit word (1 = white)."""
    bits = [(code >> (15 - i)) & 1 for i in range(16)]
    return np.array(bits, dtype=np.uint8).reshape(DATA_CELLS, DATA_CELLS)


def cells(tag_id: int) -> np.ndarray:
    """8x8 cell pattern (1 = white): white outer ring, black ring, 4x4 data in the middle."""
    pattern = np.zeros((TOTAL_CELLS, TOTAL_CELLS), dtype=np.uint8)
    pattern[0, :] = pattern[-1, :] = pattern[:, 0] = pattern[:, -1] = 1
    pattern[2:6, 2:6] = data_bits(tag_id)
    return pattern


def texture(tag_id: int, white: int = 255, black: int = 0) -> np.ndarray:
    """8x8 uint8 image of the tag, one pixel per cell, for perspective warping."""
    return np.where(cells(tag_id) == 1, white, black).astype(np.uint8)


def image(tag_id: int, px_per_cell: int = 10, white: int = 255, black: int = 0) -> np.ndarray:
    """Upscaled printable image of the tag (including its white border)."""
    tex = texture(tag_id, white, black)
    return np.kron(tex, np.ones((px_per_cell, px_per_cell), dtype=np.uint8))

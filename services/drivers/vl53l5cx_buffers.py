"""The VL53L5CX images the ULD uploads: firmware (86,016 B), default configuration (972 B),
default crosstalk (776 B), and the NVM read command (40 B).

ST's images are not distributed: these are placeholders with the documented size and layout
(dev-vl53l5cx.md section 4 and 6), in wire order. The configuration is 49 chained DCI blocks from
0x5450 to 0xB668 (964 bytes) carrying the documented defaults, then its trailer; the crosstalk
is 15 chained blocks from 0x9FD8 to 0xA28C (768 bytes) with the 64-zone grid at 0x34, then its
trailer. Set $BUGBOT_VL53L5CX_FIRMWARE, $BUGBOT_VL53L5CX_CONFIG or $BUGBOT_VL53L5CX_XTALK to a
file with the genuine image to upload that instead.
"""

from __future__ import annotations

import os
import struct

from services.drivers import blobs

FIRMWARE_SIZE = 0x15000
CONFIG_SIZE = 972
XTALK_SIZE = 776
NVM_CMD_SIZE = 40


def _swap4(b: bytes) -> bytes:
    out = bytearray(b)
    n = len(b) & ~3
    out[0:n:4], out[1:n:4], out[2:n:4], out[3:n:4] = b[3:n:4], b[2:n:4], b[1:n:4], b[0:n:4]
    return bytes(out)


def _hdr(idx: int, size: int, typ: int = 0) -> bytes:
    return bytes([idx >> 8, idx & 0xFF, (size >> 4) & 0xFF, ((size & 0xF) << 4) | typ])


def _trailer(a: int, b: int, total: int) -> bytes:
    return b"\x00\x00\x00\x0f" + bytes([a, b]) + struct.pack(">H", total - 4)


def _default_configuration() -> bytes:
    fill = blobs.placeholder("vl53l5cx config fill", 1024)
    known = {   # index: host-order payload (the documented defaults)
        0x5450: bytes([4, 4, 4, 0, 8, 8, 0, 0]),                       # ZONE_CONFIG
        0x5458: bytes([0, 1, 0, 0]),                                   # FREQ_HZ
        0x545C: struct.pack("<I", 10000) + bytes(16),                  # INT_TIME (10 ms)
        0xAD30: bytes([0, 3, 0, 2, 0, 0, 0, 0]),                       # RANGING_MODE
        0xAD38: bytes([0, 0, 0, 0, 64, 0, 64, 0, 0, 4, 0, 0, 0, 0, 0, 0]),  # DSS_CONFIG
        0xAE64: bytes([2, 0, 0, 0]),                                   # target order
        0xAED8: bytes(13) + bytes([38, 0, 0]),                         # sharpener
    }
    sizes = [16] * 40 + [24, 28]                                       # 42 filler blocks
    idxs = [0x5480 + 0x180 * i for i in range(41)] + [0xB668]
    blocks = dict(known)
    pos = 0
    for idx, size in zip(idxs, sizes, strict=True):
        blocks[idx] = fill[pos:pos + size]
        pos += size
    body = b"".join(_hdr(i, len(p)) + _swap4(p) for i, p in sorted(blocks.items()))
    assert len(blocks) == 49 and len(body) == 964
    return body + _trailer(0x00, 0x01, CONFIG_SIZE)


def _default_xtalk() -> bytes:
    fill = blobs.placeholder("vl53l5cx xtalk fill", 1024)
    grid = struct.pack("<64I", *[(1000 + 7 * z) for z in range(64)])
    layout = [(0x9FD8, 4), (0x9FDC, 20), (0x9FF0, 12)]
    body = bytearray()
    pos = 0
    for idx, size in layout:
        body += _hdr(idx, size) + fill[pos:pos + size]
        pos += size
    body += _hdr(0x9FFC, 64, 4) + _swap4(grid)                         # grid at 0x34
    rest = [(0xA0FC + 0x30 * i, 44) for i in range(9)] + [(0xA28C, 16)]
    body += _hdr(0xA0EC, 4) + fill[pos:pos + 4]
    pos += 4
    for idx, size in rest:
        body += _hdr(idx, size) + fill[pos:pos + size]
        pos += size
    assert len(body) == 768
    return bytes(body) + _trailer(0x05, 0x01, XTALK_SIZE)


def _nvm_cmd() -> bytes:
    desc = [(0x5400, 4, 0), (0x9E14, 12, 0), (0x9E20, 20, 0), (0x9E34, 4, 0),
            (0x9E38, 64, 4), (0x9F38, 64, 2), (0x9FB8, 16, 0), (0x9FC8, 16, 0)]
    return b"".join(_hdr(i, s, t) for i, s, t in desc) + _trailer(0x02, 0x02, NVM_CMD_SIZE)


VL53L5CX_FIRMWARE: bytes = blobs.load("vl53l5cx firmware", FIRMWARE_SIZE,
                                      "BUGBOT_VL53L5CX_FIRMWARE")
VL53L5CX_DEFAULT_CONFIGURATION: bytes = (
    blobs.load("-", CONFIG_SIZE, "BUGBOT_VL53L5CX_CONFIG")
    if os.environ.get("BUGBOT_VL53L5CX_CONFIG") else _default_configuration())
VL53L5CX_DEFAULT_XTALK: bytes = (
    blobs.load("-", XTALK_SIZE, "BUGBOT_VL53L5CX_XTALK")
    if os.environ.get("BUGBOT_VL53L5CX_XTALK") else _default_xtalk())
VL53L5CX_GET_NVM_CMD: bytes = _nvm_cmd()

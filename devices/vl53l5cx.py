"""ST VL53L5CX 8x8 ToF sensor at 0x29, register level, as ULD 1.1.1 drives it (dev-vl53l5cx.md).

16-bit big-endian index, auto-increment on reads and writes, pointer kept across STOP, page
register 0x7FFF (a write that starts at 0x7FFF selects the page); the 0x0006 / 0x0021 boot state
machines the ULD polls (no host timeout: an incomplete image keeps 0x0006 at 0x01 for ever);
the 86,016-byte firmware download into pages 9-11 checked for per-window coverage, order and
bounds (the genuine image is recognised by its CRC-32, a placeholder is accepted); the UI command
protocol (a write touching 0x2FFF), status word at 0x2C00, responses at 0x2C04; the DCI store in
wire order seeded with built-in defaults at every reboot; NVM, offset, crosstalk and default
configuration uploads; resolution and frequency with the UM2884 range check (an out-of-range
FREQ_HZ is answered with error status 0x7F and the old value kept); start/stop, the data-ready
stream count, and the 1,440-byte 8x8 results block synthesised byte for byte from the world's
per-zone distances, with the range noise, maximum range and target status of section 12.
"""

from __future__ import annotations

import functools
import math
import random
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from devices.i2c_bus import I2CDevice

VL53L5CX_ADDR = 0x29
DEVICE_ID = 0xF0
REVISION_ID = 0x02
PAGE_REG = 0x7FFF
FW_WINDOWS = {0x09: (0x00000, 0x8000), 0x0A: (0x08000, 0x8000), 0x0B: (0x10000, 0x5000)}
FW_SIZE = 0x15000                       # 86,016 bytes
FW_CRC32 = 0xD867A331                   # genuine ST image, in upload order
CONFIG_CRC32 = 0xA315E7F7               # genuine default configuration (972 bytes)
XTALK_CRC32 = 0x2416021B                # genuine default crosstalk (776 bytes)
UI_BASE = 0x2C00                        # status word 0x2C00..0x2C03
UI_START = 0x2C04
UI_END = 0x2FFF
TRAILER_MAGIC = b"\x00\x00\x00\x0f"
START_CMD = b"\x00\x03\x00\x00"
CMD_DONE = b"\x02\x03\x00\x00"
CMD_ERROR = b"\x02\x03\x7f\x00"
CMD_BUSY = b"\x00\x00\x00\x00"

# DCI indices (host names from the ULD)
DCI_ZONE_CONFIG = 0x5450
DCI_FREQ_HZ = 0x5458
DCI_INT_TIME = 0x545C
DCI_RANGING_MODE = 0xAD30
DCI_DSS_CONFIG = 0xAD38
DCI_TARGET_ORDER = 0xAE64
DCI_SHARPENER = 0xAED8
DCI_SINGLE_RANGE = 0xCD5C
DCI_OUTPUT_CONFIG = 0xCD60
DCI_OUTPUT_ENABLES = 0xCD68
DCI_OUTPUT_LIST = 0xCD78
DCI_PIPE_CONTROL = 0xCF78

# Built-in DCI defaults in host order (dev-vl53l5cx.md section 4 table)
DCI_DEFAULTS_HOST: dict[int, bytes] = {
    DCI_ZONE_CONFIG: bytes([4, 4, 4, 0, 8, 8, 0, 0]),
    DCI_FREQ_HZ: bytes([0, 1, 0, 0]),
    DCI_INT_TIME: struct.pack("<I", 5000) + bytes(16),
    DCI_RANGING_MODE: bytes([0, 3, 0, 2, 0, 0, 0, 0]),
    DCI_DSS_CONFIG: bytes([0, 0, 0, 0, 64, 0, 64, 0, 0, 4, 0, 0, 0, 0, 0, 0]),
    DCI_TARGET_ORDER: bytes([2, 0, 0, 0]),
    DCI_SHARPENER: bytes(13) + bytes([38, 0, 0]),
    DCI_SINGLE_RANGE: bytes(4),
    DCI_OUTPUT_CONFIG: bytes(8),
    DCI_OUTPUT_ENABLES: bytes(16),
    DCI_OUTPUT_LIST: bytes(48),
    DCI_PIPE_CONTROL: bytes(4),
}

# Results block layout: (index, type, bytes per zone) or fixed (index, 0, size); section 10
RESULT_BLOCKS = (
    ("metadata", 0x54B4, 0, 12),
    ("common", 0x54C0, 0, 4),
    ("ambient", 0x54D0, 4, None),
    ("spads", 0x55D0, 4, None),
    ("nb_targets", 0xCF7C, 1, None),
    ("signal", 0xCFBC, 4, None),
    ("sigma", 0xD2BC, 2, None),
    ("distance", 0xD33C, 2, None),
    ("reflectance", 0xD43C, 1, None),
    ("status", 0xD47C, 1, None),
    ("motion", 0xCC50, 0, 140),
)
PREAMBLE = 16
TAIL = 8


def swap4(b: bytes | bytearray) -> bytes:
    """Reverse every 4-byte group (the host's SwapBuffer); a tail shorter than 4 is kept."""
    n = len(b) - (len(b) & 3)
    out = bytearray(b)
    out[0:n:4] = b[3:n:4]
    out[1:n:4] = b[2:n:4]
    out[2:n:4] = b[1:n:4]
    out[3:n:4] = b[0:n:4]
    return bytes(out)


def block_header(idx: int, size: int, typ: int) -> bytes:
    """Wire bytes of a DCI/results block header."""
    return bytes([idx >> 8, idx & 0xFF, (size >> 4) & 0xFF, ((size & 0xF) << 4) | (typ & 0xF)])


def parse_blocks(body: bytes) -> tuple[list[tuple[int, bytes]], bool]:
    """Walk chained block headers; returns [(index, payload)] and whether they chain exactly."""
    out: list[tuple[int, bytes]] = []
    off = 0
    n = len(body)
    while off + 4 <= n:
        idx = (body[off] << 8) | body[off + 1]
        size = (body[off + 2] << 4) | (body[off + 3] >> 4)
        typ = body[off + 3] & 0xF
        plen = typ * size if 1 < typ < 13 else size
        if off + 4 + plen > n:
            return out, False
        out.append((idx, bytes(body[off + 4:off + 4 + plen])))
        off += 4 + plen
    return out, off == n


@functools.lru_cache(maxsize=8)
def results_layout(zones: int) -> tuple[list[tuple[str, int, int, int, int]], int]:
    """Offsets of the results blocks for a resolution: [(name, off, idx, typ, size)], total."""
    out = []
    off = PREAMBLE
    for name, idx, per_zone, fixed in RESULT_BLOCKS:
        if fixed is not None:
            typ, size, plen = 0, fixed, fixed
        else:
            typ, size, plen = per_zone, zones, per_zone * zones
        out.append((name, off, idx, typ, size))
        off += 4 + plen
    return out, off + TAIL


@dataclass
class Vl53Errors:
    """Range non-idealities (section 12); `ideal()` gives exact, always-valid returns."""

    max_range_inner_mm: float = 1900.0   # white target, dark, 8x8 at 15 Hz
    max_range_corner_mm: float = 1600.0
    min_range_mm: float = 20.0
    near_sigma_mm: float = 6.0           # 20-200 mm
    far_sigma_frac: float = 0.025        # > 200 mm, dark
    dropout_band: float = 0.15           # the last 15 % below the max range ...
    dropout_p: float = 0.10              # ... loses 10 % of returns (90 % detection rate)
    edge_status9: bool = True            # status 9 where a neighbour differs by > 30 %
    first_frame_status6: float = 0.0     # fraction of zones flagged 6 in the first frame

    @classmethod
    def ideal(cls) -> Vl53Errors:
        """No noise, no dropout, 4 m range, all status 5."""
        return cls(4000.0, 4000.0, 0.0, 0.0, 0.0, 0.0, 0.0, False, 0.0)


def _floats(zones: Any) -> list[float]:
    """Per-zone values (an array or a sequence) as Python floats."""
    return np.asarray(zones, dtype=float).tolist()


def _bools(zones: Any) -> list[bool]:
    """Per-zone flags (an array or a sequence) as Python bools."""
    return np.asarray(zones, dtype=bool).tolist()


def _downsample(dist: list[float], valid: list[bool], sig: list[float] | None,
                edge: list[bool] | None) -> tuple[list[float], list[bool], list[float] | None,
                                                  list[bool] | None]:
    """8x8 -> 4x4: each 2x2 block reports its nearest valid zone."""
    d4: list[float] = []
    v4: list[bool] = []
    s4: list[float] = []
    e4: list[bool] = []
    for r in range(4):
        for c in range(4):
            cells = [8 * (2 * r + dr) + 2 * c + dc for dr in (0, 1) for dc in (0, 1)]
            ok = [i for i in cells if valid[i]]
            best = min(ok, key=lambda i: dist[i]) if ok else cells[0]
            d4.append(dist[best] if ok else 0.0)
            v4.append(bool(ok))
            s4.append(sig[best] if sig is not None else 0.0)
            e4.append(edge[best] if edge is not None else False)
    return d4, v4, (s4 if sig is not None else None), (e4 if edge is not None else None)


class VL53L5CX(I2CDevice):
    """Register-level VL53L5CX driven by the world's per-zone ranges."""

    name = "vl53l5cx"

    # slots: many attributes; see emu.kernel.Kernel.__slots__ (CPython's fast attribute paths;
    # the base class's __dict__ takes the others)
    __slots__ = (
        "_block", "_block_n", "_cap", "_cap_n", "_cmd_at", "_cmd_status", "_fw",
        "_fw_access", "_fw_next", "_gen", "_mcu_armed", "_mcu_at", "_mem", "_nvm",
        "_period", "_res", "_res_key", "_reset_held", "_rng", "_rom_at", "_sc_last",
        "_size", "_snap", "_stop_at", "_stream_base", "_t_start", "_ui", "clock",
        "cmd_latency_ns", "commands", "config_genuine", "dci", "errors", "flip_lr",
        "flip_ud", "frames_produced", "freeze_stream", "freq_mode", "image_errors",
        "image_genuine", "kernel", "mcu_boot_ns", "offset_matches_nvm", "page",
        "powered", "ptr", "ranging", "rom_boot_ns", "stop_latency_ns", "tear", "world",
        "xtalk_genuine",
    )

    def __init__(self, world: Any = None, clock: Callable[[], int] | None = None, *,
                 address: int = VL53L5CX_ADDR, rng: random.Random | None = None,
                 errors: Vl53Errors | None = None, rom_boot_ns: int = 3_000_000,
                 mcu_boot_ns: int = 50_000, cmd_latency_ns: int = 50_000,
                 stop_latency_ns: int = 2_000_000, freq_mode: str = "reject",
                 flip_lr: bool = False, flip_ud: bool = False, tear: bool = False,
                 freeze_stream: bool = False) -> None:
        super().__init__(clock)
        self.addresses = (address,)
        self.world = world
        self.errors = errors      # None: the world's noisy reading if it has one, else defaults
        self.rom_boot_ns = rom_boot_ns
        self.mcu_boot_ns = mcu_boot_ns
        self.cmd_latency_ns = cmd_latency_ns
        self.stop_latency_ns = stop_latency_ns
        if freq_mode not in ("reject", "lenient"):
            raise ValueError("freq_mode is 'reject' or 'lenient'")
        self.freq_mode = freq_mode
        self.flip_lr = flip_lr
        self.flip_ud = flip_ud
        self.tear = tear
        self.freeze_stream = freeze_stream
        self._rng = rng
        self.frames_produced = 0
        self.commands: list[tuple[str, int]] = []
        self._res_key: Any = None   # the ZONE_CONFIG bytes that _res and _size were derived from
        self._res = 0
        self._size = 0
        self.power_on_reset(0)

    # ---- state ----------------------------------------------------------------------------
    def power_on_reset(self, t_ns: int) -> None:
        """POR: page 0, memories cleared, then the soft-reset state."""
        self.page = 0
        self.ptr = 0
        self._mem = {0: bytearray(0x8000), 1: bytearray(0x8000), 2: bytearray(0x8000)}
        self._ui = bytearray(0x400)
        self.image_genuine = False
        self.config_genuine = False
        self.xtalk_genuine = False
        self._soft_reset(t_ns)
        self._rom_at: int | None = None      # a power-on leaves 0x0006 at 0 until a reboot

    def _soft_reset(self, t: int) -> None:
        self._reset_held = True
        self._rom_at = None
        self._mcu_armed = False
        self._mcu_at: int | None = None
        self._stop_at: int | None = None
        self._fw_access = False
        self._fw = bytearray(FW_SIZE)
        self._fw_next = {p: 0 for p in FW_WINDOWS}
        self.image_errors: list[str] = []
        self.dci: dict[int, bytes] = {i: swap4(v) for i, v in DCI_DEFAULTS_HOST.items()}
        self._cmd_status = CMD_BUSY
        self._cmd_at = 0
        self._nvm: bytes | None = None
        self.offset_matches_nvm: bool | None = None
        self._stop_ranging()
        self._stream_base = 0
        self.ranging = False

    def _stop_ranging(self) -> None:
        self.ranging = False
        self._t_start = 0
        self._period = 0
        self._gen = getattr(self, "_gen", 0) + 1
        self._cap_n = 0
        self._cap: dict[str, list[int]] | None = None
        self._block: bytes | None = None
        self._block_n = -1
        self._snap: bytes | None = None
        self._sc_last = 0xFF

    @property
    def image_complete(self) -> bool:
        """All three firmware windows covered in order, without errors."""
        return not self.image_errors and all(
            self._fw_next[p] == FW_WINDOWS[p][1] for p in FW_WINDOWS)

    @property
    def resolution(self) -> int:
        """Zones from ZONE_CONFIG b0 * b1 (host order)."""
        z = self.dci[DCI_ZONE_CONFIG]
        if z is not self._res_key:  # recomputed only when the (immutable) DCI entry is replaced
            h = swap4(z)
            self._res_key = z if type(z) is bytes else None
            self._res = h[0] * h[1]
            self._size = results_layout(self._res)[1]
        return self._res

    @property
    def frequency_hz(self) -> int:
        """FREQ_HZ b1 (host order)."""
        return swap4(self.dci[DCI_FREQ_HZ])[1]

    def max_frequency(self, zones: int | None = None) -> int:
        """UM2884 Table 2: 15 Hz at 8x8, 60 Hz at 4x4."""
        return 15 if (zones or self.resolution) == 64 else 60

    def _rng_get(self) -> random.Random:
        if self._rng is None:
            k = self.kernel
            self._rng = k.rng(f"dev.vl53l5cx.{self.addresses[0]:02x}") if k is not None \
                else random.Random(0)
        return self._rng

    # ---- bus side ---------------------------------------------------------------------------
    def i2c_write(self, addr: int, data: bytes, t_ns: int) -> int:
        """[index_hi, index_lo, data...]: page select, registers, firmware, UI window."""
        n = len(data)
        if n < 2:
            return n
        idx = (data[0] << 8) | data[1]
        if n == 2:
            self.ptr = idx
            return n
        if idx == PAGE_REG:
            self.page = data[2]
            self.ptr = idx
            return n
        payload = data[2:]
        m = n - 2
        page = self.page
        self.ptr = (idx + m) & 0xFFFF
        if page in FW_WINDOWS:
            self._fw_write(page, idx, payload)
        elif page == 2:
            if idx >= UI_BASE:
                lo = idx - UI_BASE
                hi = min(lo + m, 0x400)
                self._ui[lo:hi] = payload[:hi - lo]
                if idx + m - 1 >= UI_END:
                    self._command(t_ns)
            else:
                mem = self._mem[2]
                mem[idx:idx + m] = payload
                if idx <= 0x0003 < idx + m and payload[0x0003 - idx] == 0x0D:
                    self._fw_access = True
        elif page == 0:
            mem = self._mem[0]
            for i, v in enumerate(payload):
                a = idx + i
                if a < 0x8000:
                    mem[a] = v
                    self._p0_write(a, v, t_ns)
        elif page in self._mem:
            self._mem[page][idx:idx + m] = payload
        return n

    def i2c_read(self, addr: int, n: int, t_ns: int) -> bytes:
        """Read n bytes at the pointer (auto-increment kept for the next read)."""
        p = self.ptr
        self.ptr = (p + n) & 0xFFFF
        page = self.page
        if p == PAGE_REG:
            return bytes([page]) + bytes(n - 1)
        if page == 2:
            if self.dci[DCI_ZONE_CONFIG] is not self._res_key:  # _read_size(), inlined
                self.resolution  # noqa: B018 - refreshes the cached size
            if p + n <= self._size:
                if p == 0 or self.tear or self._snap is None:
                    self._snap = self._current_block(t_ns)
                return self._snap[p:p + n]
            if p >= UI_BASE:
                lo = p - UI_BASE
                ui = self._ui
                if lo < 4:
                    st = self._cmd_status if t_ns >= self._cmd_at else CMD_BUSY
                    ui[0:4] = st
                out = bytes(ui[lo:lo + n])
                return out + bytes(n - len(out))
            return bytes(self._mem[2][p:p + n]) + bytes(max(0, p + n - 0x8000))
        if page == 0:
            mem = self._mem[0]
            return bytes(self._p0_read(a, t_ns) if a < 0x8000 else 0 for a in range(p, p + n)) \
                if n <= 8 else bytes(mem[p:p + n])
        if page == 1:
            return bytes(self._p1_read(a) for a in range(p, p + n)) if n <= 8 \
                else bytes(self._mem[1][p:p + n])
        return bytes(n)

    # ---- pages 0 and 1 ----------------------------------------------------------------------
    def _p0_write(self, a: int, v: int, t: int) -> None:
        if a == 0x000A:
            if v == 0x03:
                self._soft_reset(t)
                if self.kernel is not None:
                    self.kernel.event("vl53l5cx_reset", t_ns=t)
            elif v == 0x01 and self._reset_held:
                self._reset_held = False
                self._rom_at = t + self.rom_boot_ns
        elif a == 0x000B:
            if v == 0x00:
                self._mcu_armed = True
            elif v == 0x01 and self._mcu_armed:
                self._mcu_armed = False
                if self.image_complete:
                    self._mcu_at = t + self.mcu_boot_ns
                    self._check_image()
                elif self.kernel is not None:
                    self.kernel.event("vl53l5cx_boot_failed", errors=list(self.image_errors),
                                      t_ns=t)
        elif a == 0x0014:
            if v == 0x01 and self._mem[0][0x0015] == 0x16:
                self._stop_ranging()
                self._stop_at = t + self.stop_latency_ns
            elif v == 0x00:
                self._stop_at = None

    def _p0_read(self, a: int, t: int) -> int:
        if a == 0x0000:
            return DEVICE_ID
        if a == 0x0001:
            return REVISION_ID
        if a == 0x0006:
            v = 0x00
            if self._rom_at is not None and t >= self._rom_at:
                v = 0x01
                if self._mcu_at is not None and t >= self._mcu_at:
                    v = 0x00
            if self._stop_at is not None and t >= self._stop_at:
                v |= 0x80
            return v
        return self._mem[0][a]

    def _p1_read(self, a: int) -> int:
        if a == 0x0021:
            return 0x10 if self._fw_access else 0x00
        return self._mem[1][a] if a < 0x8000 else 0

    # ---- firmware download ------------------------------------------------------------------
    def _fw_write(self, page: int, idx: int, payload: bytes) -> None:
        base, size = FW_WINDOWS[page]
        m = len(payload)
        if idx != self._fw_next[page]:
            self.image_errors.append(
                f"page 0x{page:02X}: chunk at 0x{idx:04X}, expected 0x{self._fw_next[page]:04X}")
        if idx + m > size:
            self.image_errors.append(f"page 0x{page:02X}: chunk at 0x{idx:04X}+{m} beyond window")
            m = max(0, size - idx)
        self._fw[base + idx:base + idx + m] = payload[:m]
        self._fw_next[page] = idx + m

    def _check_image(self) -> None:
        self.image_genuine = zlib.crc32(self._fw) == FW_CRC32
        if not self.image_genuine and self.kernel is not None:
            self.kernel.event("vl53l5cx_image", genuine=False,
                              crc32=f"{zlib.crc32(self._fw):08x}")

    # ---- UI commands ------------------------------------------------------------------------
    def _command(self, t: int) -> None:
        ui = self._ui
        last4 = bytes(ui[0x3FC:0x400])
        self._cmd_at = t + self.cmd_latency_ns
        if last4 == START_CMD:
            self.commands.append(("start", t))
            self._cmd_status = self._start(t)
            return
        a, b, length = last4[0], last4[1], (last4[2] << 8) | last4[3]
        total = length + 4
        lo = 0x400 - total
        if lo < 4 or bytes(ui[0x3F8:0x3FC]) != TRAILER_MAGIC:
            self.commands.append(("bad", t))
            self._cmd_status = CMD_ERROR
            return
        body = bytes(ui[lo:0x3F8])
        handler = self._COMMANDS.get((a, b))
        if handler is None:
            self.commands.append((f"unknown {a:02X}{b:02X}", t))
            self._cmd_status = CMD_ERROR
            return
        self._cmd_status = handler(self, body, t)

    def _cmd_dci_read(self, body: bytes, t: int) -> bytes:
        self.commands.append(("dci_read", t))
        hdr = body[0:4]
        idx = (hdr[0] << 8) | hdr[1]
        size = (hdr[2] << 4) | (hdr[3] >> 4)
        data = self.dci.get(idx, b"")[:size]
        resp = hdr + data + bytes(size - len(data)) + bytes(8)
        self._ui[4:4 + len(resp)] = resp
        return CMD_DONE

    def _cmd_blocks(self, body: bytes, t: int) -> bytes:
        self.commands.append(("dci_write", t))
        if self.ranging:
            return CMD_ERROR
        blocks, _ = parse_blocks(body)
        status = CMD_DONE
        for idx, payload in blocks:
            if idx == DCI_FREQ_HZ and not self._freq_ok(payload):
                status = CMD_ERROR
                continue
            self.dci[idx] = payload
        if len(body) == 768:
            self.xtalk_genuine = zlib.crc32(body + self._ui[0x3F8:0x400]) == XTALK_CRC32
        return status

    def _cmd_config(self, body: bytes, t: int) -> bytes:
        self.commands.append(("config", t))
        if self.ranging:
            return CMD_ERROR
        self.config_genuine = zlib.crc32(body + self._ui[0x3F8:0x400]) == CONFIG_CRC32
        blocks, exact = parse_blocks(body)
        if exact and len(body) == 964:
            for idx, payload in blocks:
                self.dci[idx] = payload
        return CMD_DONE

    def _cmd_offset(self, body: bytes, t: int) -> bytes:
        self.commands.append(("offset", t))
        if self.ranging:
            return CMD_ERROR
        if self.resolution == 64 and self._nvm is not None:
            self.offset_matches_nvm = body[:480] == self._nvm[8:488]
        blocks, _ = parse_blocks(body)
        for idx, payload in blocks:
            self.dci[idx] = payload
        return CMD_DONE

    def _cmd_nvm(self, body: bytes, t: int) -> bytes:
        self.commands.append(("nvm", t))
        resp = bytearray()
        for off in range(0, len(body) - 3, 4):
            hdr = body[off:off + 4]
            size = (hdr[2] << 4) | (hdr[3] >> 4)
            typ = hdr[3] & 0xF
            plen = typ * size if 1 < typ < 13 else size
            resp += hdr + bytes(plen)              # per-part calibration: zeros
        resp += bytes(max(0, 492 - len(resp)))
        self._nvm = bytes(resp)
        self._ui[4:4 + len(resp)] = resp
        return CMD_DONE

    _COMMANDS: dict[tuple[int, int], Callable[[VL53L5CX, bytes, int], bytes]] = {
        (0x00, 0x02): _cmd_dci_read,
        (0x05, 0x01): _cmd_blocks,
        (0x00, 0x01): _cmd_config,
        (0x03, 0x01): _cmd_offset,
        (0x02, 0x02): _cmd_nvm,
    }

    def _freq_ok(self, payload: bytes) -> bool:
        f = swap4(payload)[1] if len(payload) >= 4 else 0
        if 1 <= f <= self.max_frequency():
            return True
        if self.kernel is not None:
            self.kernel.event("vl53l5cx_freq_rejected", hz=f, mode=self.freq_mode)
        return self.freq_mode == "lenient"

    # ---- ranging ----------------------------------------------------------------------------
    def _read_size(self) -> int:
        if self.dci[DCI_ZONE_CONFIG] is not self._res_key:
            self.resolution  # noqa: B018 - refreshes the cached size
        return self._size

    def _start(self, t: int) -> bytes:
        cfg = swap4(self.dci.get(DCI_OUTPUT_CONFIG, bytes(8)))
        size, nblocks = struct.unpack("<II", cfg[:8])
        if size != self._read_size() or nblocks != 13:
            if self.kernel is not None:
                self.kernel.event("vl53l5cx_bad_output_config", size=size, blocks=nblocks)
            return CMD_ERROR
        zones = self.resolution
        f = max(1, min(self.frequency_hz, self.max_frequency(zones)))
        t_int = struct.unpack("<I", swap4(self.dci[DCI_INT_TIME])[:4])[0] or 5000
        n_int = 4 if zones == 64 else 1
        period = max(round(1e9 / f), n_int * t_int * 1000 + 1_000_000)
        self._stop_ranging()
        self.ranging = True
        self._t_start = t
        self._period = period
        gen = self._gen
        k = self.kernel
        if k is not None and hasattr(k, "call_at"):
            k.call_at(t + period, self._tick, gen, 1)
        return CMD_DONE

    def _tick(self, gen: int, n: int) -> None:
        if gen != self._gen or not self.ranging:
            return
        self._ensure_frame(n)
        self.kernel.call_at(self._t_start + (n + 1) * self._period, self._tick, gen, n + 1)

    def _frame_at(self, t: int) -> int:
        cap = self._cap_n
        if not self.ranging or t < self._t_start:
            return cap
        n = (t - self._t_start) // self._period
        return n if n > cap else cap  # max(cap, n)

    def _ensure_frame(self, n: int) -> None:
        if n <= self._cap_n:
            return
        self._cap_n = n
        self._cap = self._capture(n, self._t_start + n * self._period)
        self.frames_produced += 1

    def stream_count(self, n: int) -> int:
        """Stream count of frame n (1-based): 0..254, never 255."""
        if self.freeze_stream:
            return 0
        return (n - 1) % 255

    def _current_block(self, t: int) -> bytes:
        n = self._frame_at(t)
        if n and n != self._cap_n:
            self._ensure_frame(n)
        if self._cap is None:
            size = self._read_size()
            return b"\xff\x00\x00\x00" + bytes(size - 4)
        if self._block_n != self._cap_n:
            self._block = self._build_block(self.stream_count(self._cap_n), self._cap)
            self._block_n = self._cap_n
        return self._block  # type: ignore[return-value]

    def _capture(self, n: int, t_frame: int) -> dict[str, list[int]]:
        zones = self.resolution
        side = 8 if zones == 64 else 4
        w = self.world
        sig: list[float] | None = None
        edge: list[bool] | None = None
        e = self.errors
        if w is not None:
            w.advance_to(t_frame)
            reading = getattr(w, "tof_reading", None) if e is None else None
            if reading is not None:          # the world applies noise, limits and dropouts
                r = reading()
                dist, valid = _floats(r.dist_mm), _bools(r.valid)
                sig, edge = _floats(r.sigma_mm), _bools(r.edge)
            else:
                d0, v0 = w.tof_truth()
                dist, valid = _floats(d0), _bools(v0)
        else:
            dist, valid = [0.0] * 64, [False] * 64
        if e is None:
            e = Vl53Errors() if sig is None else Vl53Errors.ideal()
        if self.flip_lr or self.flip_ud:
            order = [8 * (7 - r if self.flip_ud else r) + (7 - c if self.flip_lr else c)
                     for r in range(8) for c in range(8)]
            dist = [dist[i] for i in order]
            valid = [valid[i] for i in order]
            if sig is not None and edge is not None:
                sig = [sig[i] for i in order]
                edge = [edge[i] for i in order]
        if side == 4:
            dist, valid, sig, edge = _downsample(dist, valid, sig, edge)
        rng = self._rng_get()
        half = (side - 1) / 2.0
        r_corner = math.hypot(half, half)
        spads = [256] * zones
        ambient = [40] * zones
        nb_targets = [0] * zones
        status = [0] * zones
        distance = [0] * zones
        sigmas = [0] * zones
        signal = [0] * zones
        reflectance = [0] * zones
        out: dict[str, list[int]] = {
            "distance": distance, "status": status, "nb_targets": nb_targets, "sigma": sigmas,
            "signal": signal, "ambient": ambient, "spads": spads, "reflectance": reflectance}
        first = n == 1 and e.first_frame_status6 > 0.0
        meas = [0.0] * zones
        hypot = math.hypot
        inner, corner = e.max_range_inner_mm, e.max_range_corner_mm
        min_range, dropout_p = e.min_range_mm, e.dropout_p
        near_sigma, far_frac = e.near_sigma_mm, e.far_sigma_frac
        for z in range(zones):
            if not valid[z]:
                continue
            d = dist[z]
            if sig is None:
                r, c = divmod(z, side)
                maxr = inner - (inner - corner) * hypot(r - half, c - half) / r_corner
                if d > maxr or d < min_range:
                    continue
                if dropout_p and d > (1.0 - e.dropout_band) * maxr \
                        and rng.random() < dropout_p:
                    continue
                sigma = near_sigma if d <= 200.0 else far_frac * d
                dm = d + (rng.gauss(0.0, sigma) if sigma else 0.0)
            else:
                sigma, dm = sig[z], d
            meas[z] = dm
            nb_targets[z] = 1
            status[z] = 6 if first and rng.random() < e.first_frame_status6 else 5
            # the clamps max(lo, min(hi, v)) written out (the same results)
            v = round(4.0 * dm)
            distance[z] = 32767 if v > 32767 else -32768 if v < -32768 else v
            v = round(128.0 * (1.0 if sigma < 1.0 else sigma))
            sigmas[z] = v if v < 0xFFFF else 0xFFFF
            v = round(2048 * 4.0e5 / (20.0 if dm < 20.0 else dm) ** 2)
            signal[z] = v if v < 0xFFFFFFFF else 0xFFFFFFFF
            reflectance[z] = 50
        for z in range(zones):
            if status[z] != 5:
                continue
            if edge is not None:
                if edge[z]:
                    status[z] = 9
                continue
            if not e.edge_status9:
                continue
            r, c = divmod(z, side)
            for rr, cc in ((r - 1, c), (r + 1, c), (r, c - 1), (r, c + 1)):
                if 0 <= rr < side and 0 <= cc < side:
                    m = meas[rr * side + cc]
                    if m and abs(m - meas[z]) > 0.3 * meas[z]:
                        status[z] = 9
                        break
        return out

    def _build_block(self, sc: int, cap: dict[str, list[int]]) -> bytes:
        zones = len(cap["distance"])
        layout, total = results_layout(zones)
        host = bytearray(total)
        host[0:4] = bytes([0x10, 0x05, 0x05, sc])        # wire: sc, 05, 05, 10
        fmt = {4: "I", 2: "h", 1: "B"}
        for name, off, idx, typ, size in layout:
            struct.pack_into("<I", host, off, (idx << 16) | (size << 4) | typ)
            if typ and name in cap:
                f = "H" if name == "sigma" else fmt[typ]
                struct.pack_into(f"<{zones}{f}", host, off + 4, *cap[name])
        return swap4(host)

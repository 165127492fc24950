"""The subset of ST's VL53L5CX ULD 1.1.1 (vl53l5cx_api) this firmware uses.

Written from dev-vl53l5cx.md: the init sequence of section 5 step by step, the poll loop of
section 3 (read, sleep 10 ms, check; no timeout exit), the UI command protocol of section 4 (DCI
read/write, offset/crosstalk/configuration uploads, NVM read), resolution and frequency,
start/stop (section 8), data ready (section 9) and the results parse (section 10). Status codes
OR together as in C (uint8). Functions with outputs return (status, value).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from services.drivers import vl53l5cx_buffers as buffers
from services.drivers.vl53l5cx_platform import (
    RdByte,
    RdMulti,
    SwapBuffer,
    VL53L5CX_Platform,
    WaitMs,
    WrByte,
    WrMulti,
)

VL53L5CX_STATUS_OK = 0
VL53L5CX_STATUS_TIMEOUT_ERROR = 1
VL53L5CX_MCU_ERROR = 66
VL53L5CX_STATUS_INVALID_PARAM = 127
VL53L5CX_STATUS_ERROR = 255
VL53L5CX_DEVICE_ID = 0xF0
VL53L5CX_REVISION_ID = 0x02
VL53L5CX_RESOLUTION_4X4 = 16
VL53L5CX_RESOLUTION_8X8 = 64
VL53L5CX_NB_TARGET_PER_ZONE = 1
VL53L5CX_UI_CMD_STATUS = 0x2C00
VL53L5CX_UI_CMD_START = 0x2C04
VL53L5CX_UI_CMD_END = 0x2FFF
VL53L5CX_OFFSET_BUFFER_SIZE = 488
VL53L5CX_XTALK_BUFFER_SIZE = 776
VL53L5CX_NVM_DATA_SIZE = 492
VL53L5CX_TEMPORARY_BUFFER_SIZE = 1452
VL53L5CX_DCI_ZONE_CONFIG = 0x5450
VL53L5CX_DCI_FREQ_HZ = 0x5458
VL53L5CX_DCI_INT_TIME = 0x545C
VL53L5CX_DCI_DSS_CONFIG = 0xAD38
VL53L5CX_DCI_SINGLE_RANGE = 0xCD5C
VL53L5CX_DCI_OUTPUT_CONFIG = 0xCD60
VL53L5CX_DCI_OUTPUT_ENABLES = 0xCD68
VL53L5CX_DCI_OUTPUT_LIST = 0xCD78
VL53L5CX_DCI_PIPE_CONTROL = 0xCF78

# Output blocks requested at start: (index, type); type 0 blocks have a fixed size.
START_BH = 0x0000000D
OUTPUTS = ((0x54B4, 0, 12), (0x54C0, 0, 4), (0x54D0, 4, None), (0x55D0, 4, None),
           (0xCF7C, 1, None), (0xCFBC, 4, None), (0xD2BC, 2, None), (0xD33C, 2, None),
           (0xD43C, 1, None), (0xD47C, 1, None), (0xCC50, 0, 140))
OUTPUT_BH_ENABLE = (0x00000FFF, 0x00000000, 0x00000000, 0xC0000000)
IDX_METADATA, IDX_AMBIENT, IDX_SPADS, IDX_NB_TARGETS = 0x54B4, 0x54D0, 0x55D0, 0xCF7C
IDX_SIGNAL, IDX_SIGMA, IDX_DISTANCE = 0xCFBC, 0xD2BC, 0xD33C
IDX_REFLECTANCE, IDX_STATUS, IDX_MOTION = 0xD43C, 0xD47C, 0xCC50

# 4x4 rewrite of the offset and crosstalk data (the vendor values are not published;
# placeholders of the documented extent: offset bytes 16-23, crosstalk 0x08-0x0F, 0x20-0x27,
# 0x134-0x137)
OFFSET_4X4_DSS = bytes([0x0F, 0x04, 0x04, 0x00, 0x08, 0x10, 0x10, 0x07])
XTALK_4X4_RES = bytes([0x0F, 0x04, 0x04, 0x17, 0x08, 0x10, 0x10, 0x07])
XTALK_4X4_DSS = bytes([0x00, 0x78, 0x00, 0x08, 0x00, 0x00, 0x00, 0x08])
XTALK_4X4_PROFILE = bytes([0xA0, 0xEC, 0x00, 0x40])
OFFSET_FOOTER = bytes([0x00, 0x00, 0x00, 0x0F, 0x03, 0x01, 0x01, 0xE4])


@dataclass
class VL53L5CX_Configuration:
    """The ULD's device struct."""

    platform: VL53L5CX_Platform
    streamcount: int = 0
    data_read_size: int = 0
    default_configuration: bytes = buffers.VL53L5CX_DEFAULT_CONFIGURATION
    default_xtalk: bytes = buffers.VL53L5CX_DEFAULT_XTALK
    offset_data: bytearray = field(default_factory=lambda: bytearray(VL53L5CX_OFFSET_BUFFER_SIZE))
    xtalk_data: bytearray = field(default_factory=lambda: bytearray(VL53L5CX_XTALK_BUFFER_SIZE))
    temp_buffer: bytearray = field(
        default_factory=lambda: bytearray(VL53L5CX_TEMPORARY_BUFFER_SIZE))
    is_auto_stop_enabled: int = 0


@dataclass
class VL53L5CX_ResultsData:
    """One frame of results (converted units, as the ULD delivers them)."""

    silicon_temp_degc: int = 0
    ambient_per_spad: list[int] = field(default_factory=lambda: [0] * 64)
    nb_spads_enabled: list[int] = field(default_factory=lambda: [0] * 64)
    nb_target_detected: list[int] = field(default_factory=lambda: [0] * 64)
    signal_per_spad: list[int] = field(default_factory=lambda: [0] * 64)
    range_sigma_mm: list[int] = field(default_factory=lambda: [0] * 64)
    distance_mm: list[int] = field(default_factory=lambda: [0] * 64)
    reflectance: list[int] = field(default_factory=lambda: [0] * 64)
    target_status: list[int] = field(default_factory=lambda: [0] * 64)
    motion_indicator: bytes = b""


# ---- helpers -------------------------------------------------------------------------------

def _poll_for_answer(p_dev: VL53L5CX_Configuration, size: int, pos: int, address: int,
                     mask: int, expected_value: int) -> int:
    """Read, sleep 10 ms, check; loops until the byte matches (there is no way out)."""
    status = 0
    timeout = 0
    buf = p_dev.temp_buffer
    while True:
        status |= RdMulti(p_dev.platform, address, buf, size)
        status |= WaitMs(p_dev.platform, 10)
        if timeout >= 200:
            status |= buf[2]
        elif size >= 4 and buf[2] >= 0x7F:
            status |= VL53L5CX_MCU_ERROR
        else:
            timeout += 1
        if (buf[pos] & mask) == expected_value:
            return status & 0xFF


def _header(index: int, size: int) -> bytes:
    return bytes([index >> 8 & 0xFF, index & 0xFF, (size & 0xFF0) >> 4, (size & 0xF) << 4])


def _send_offset_data(p_dev: VL53L5CX_Configuration, resolution: int) -> int:
    tmp = bytearray(p_dev.offset_data)
    if resolution == VL53L5CX_RESOLUTION_4X4:
        tmp[0x10:0x18] = OFFSET_4X4_DSS
        SwapBuffer(tmp, VL53L5CX_OFFSET_BUFFER_SIZE)
        sig = list(struct.unpack_from("<64I", tmp, 0x3C))
        rng = list(struct.unpack_from("<64h", tmp, 0x140))
        s4 = [0] * 64
        r4 = [0] * 64
        for j in range(4):
            for i in range(4):
                cells = [2 * i + 16 * j + d for d in (0, 1, 8, 9)]
                s4[i + 4 * j] = sum(sig[c] for c in cells) // 4
                r4[i + 4 * j] = int(sum(rng[c] for c in cells) / 4)
        struct.pack_into("<64I", tmp, 0x3C, *s4)
        struct.pack_into("<64h", tmp, 0x140, *r4)
        SwapBuffer(tmp, VL53L5CX_OFFSET_BUFFER_SIZE)
    out = bytearray(tmp[8:VL53L5CX_OFFSET_BUFFER_SIZE]) + bytearray(8)
    out[0x1E0:0x1E8] = OFFSET_FOOTER
    status = WrMulti(p_dev.platform, 0x2E18, out, VL53L5CX_OFFSET_BUFFER_SIZE)
    status |= _poll_for_answer(p_dev, 4, 1, VL53L5CX_UI_CMD_STATUS, 0xFF, 0x03)
    return status


def _send_xtalk_data(p_dev: VL53L5CX_Configuration, resolution: int) -> int:
    tmp = bytearray(p_dev.xtalk_data)
    if resolution == VL53L5CX_RESOLUTION_4X4:
        tmp[0x08:0x10] = XTALK_4X4_RES
        tmp[0x20:0x28] = XTALK_4X4_DSS
        SwapBuffer(tmp, VL53L5CX_XTALK_BUFFER_SIZE)
        sig = list(struct.unpack_from("<64I", tmp, 0x34))
        s4 = [0] * 64
        for j in range(4):
            for i in range(4):
                cells = [2 * i + 16 * j + d for d in (0, 1, 8, 9)]
                s4[i + 4 * j] = sum(sig[c] for c in cells) // 4
        struct.pack_into("<64I", tmp, 0x34, *s4)
        SwapBuffer(tmp, VL53L5CX_XTALK_BUFFER_SIZE)
        tmp[0x134:0x138] = XTALK_4X4_PROFILE
        tmp[0x78:0x7C] = bytes(4)
    status = WrMulti(p_dev.platform, 0x2CF8, tmp, VL53L5CX_XTALK_BUFFER_SIZE)
    status |= _poll_for_answer(p_dev, 4, 1, VL53L5CX_UI_CMD_STATUS, 0xFF, 0x03)
    return status


# ---- DCI ------------------------------------------------------------------------------------

def vl53l5cx_dci_read_data(p_dev: VL53L5CX_Configuration, index: int,
                           data_size: int) -> tuple[int, bytearray]:
    """Ask the firmware for a DCI block; returns (status, data in host order)."""
    rd_size = data_size + 12
    if rd_size > VL53L5CX_TEMPORARY_BUFFER_SIZE:
        return VL53L5CX_STATUS_ERROR, bytearray(data_size)
    cmd = _header(index, data_size) + bytes([0x00, 0x00, 0x00, 0x0F, 0x00, 0x02, 0x00, 0x08])
    status = WrMulti(p_dev.platform, VL53L5CX_UI_CMD_END - 11, cmd, len(cmd))
    status |= _poll_for_answer(p_dev, 4, 1, VL53L5CX_UI_CMD_STATUS, 0xFF, 0x03)
    buf = p_dev.temp_buffer
    status |= RdMulti(p_dev.platform, VL53L5CX_UI_CMD_START, buf, rd_size)
    SwapBuffer(buf, rd_size)
    return status & 0xFF, bytearray(buf[4:4 + data_size])


def vl53l5cx_dci_write_data(p_dev: VL53L5CX_Configuration, data: bytes | bytearray, index: int,
                            data_size: int) -> int:
    """Send a DCI block (host order in `data`) and wait for the firmware's answer."""
    if data_size + 12 > VL53L5CX_TEMPORARY_BUFFER_SIZE:
        return VL53L5CX_STATUS_ERROR
    body = bytearray(data[:data_size])
    SwapBuffer(body, data_size)
    n = data_size + 8
    footer = bytes([0x00, 0x00, 0x00, 0x0F, 0x05, 0x01, n >> 8 & 0xFF, n & 0xFF])
    msg = _header(index, data_size) + bytes(body) + footer
    address = VL53L5CX_UI_CMD_END - (data_size + 12) + 1
    status = WrMulti(p_dev.platform, address, msg, data_size + 12)
    status |= _poll_for_answer(p_dev, 4, 1, VL53L5CX_UI_CMD_STATUS, 0xFF, 0x03)
    return status & 0xFF


def vl53l5cx_dci_replace_data(p_dev: VL53L5CX_Configuration, index: int, data_size: int,
                              new_data: bytes, new_data_pos: int) -> int:
    """Read a DCI block, patch bytes, write it back."""
    status, data = vl53l5cx_dci_read_data(p_dev, index, data_size)
    data[new_data_pos:new_data_pos + len(new_data)] = new_data
    status |= vl53l5cx_dci_write_data(p_dev, data, index, data_size)
    return status & 0xFF


# ---- init -----------------------------------------------------------------------------------

def vl53l5cx_is_alive(p_dev: VL53L5CX_Configuration) -> tuple[int, int]:
    """(status, 1 if device ID 0xF0 and revision 0x02)."""
    p = p_dev.platform
    status = WrByte(p, 0x7FFF, 0x00)
    st, dev_id = RdByte(p, 0x0000)
    status |= st
    st, rev_id = RdByte(p, 0x0001)
    status |= st
    status |= WrByte(p, 0x7FFF, 0x02)
    return status, int(dev_id == VL53L5CX_DEVICE_ID and rev_id == VL53L5CX_REVISION_ID)


def _wr_seq(p: VL53L5CX_Platform, seq: tuple[tuple[int, int], ...]) -> int:
    status = 0
    for reg, val in seq:
        status |= WrByte(p, reg, val)
    return status


SEQ_REBOOT_1 = ((0x000C, 0x01), (0x0101, 0x00), (0x0102, 0x00), (0x010A, 0x01), (0x4002, 0x01),
                (0x4002, 0x00), (0x010A, 0x03), (0x0103, 0x01), (0x000C, 0x00), (0x000F, 0x43))
SEQ_POWER_ON = ((0x0101, 0x00), (0x0102, 0x00), (0x010A, 0x01), (0x4002, 0x01), (0x4002, 0x00),
                (0x010A, 0x03), (0x0103, 0x01), (0x400F, 0x00), (0x021A, 0x43), (0x021A, 0x03),
                (0x021A, 0x01), (0x021A, 0x00), (0x0219, 0x00), (0x021B, 0x00))
SEQ_MCU_RESET = ((0x0114, 0x00), (0x0115, 0x00), (0x0116, 0x42), (0x0117, 0x00), (0x000B, 0x00),
                 (0x000C, 0x00), (0x000B, 0x01))
FW_WINDOWS = ((0x09, 0x00000, 0x8000), (0x0A, 0x08000, 0x8000), (0x0B, 0x10000, 0x5000))


def vl53l5cx_init(p_dev: VL53L5CX_Configuration) -> int:
    """Reboot, firmware download, boot, NVM/offset/crosstalk/config uploads (section 5)."""
    p = p_dev.platform
    p_dev.default_xtalk = buffers.VL53L5CX_DEFAULT_XTALK
    p_dev.default_configuration = buffers.VL53L5CX_DEFAULT_CONFIGURATION
    p_dev.is_auto_stop_enabled = 0
    # 3. SW reboot
    status = _wr_seq(p, ((0x7FFF, 0x00), (0x0009, 0x04), (0x000F, 0x40), (0x000A, 0x03)))
    # 4.
    st, _ = RdByte(p, 0x7FFF)
    status |= st
    status |= _wr_seq(p, SEQ_REBOOT_1)
    status |= WaitMs(p, 1)
    status |= _wr_seq(p, ((0x000F, 0x40), (0x000A, 0x01)))
    status |= WaitMs(p, 100)
    # 5. wait for the ROM boot
    status |= WrByte(p, 0x7FFF, 0x00)
    status |= _poll_for_answer(p_dev, 1, 0, 0x06, 0xFF, 1)
    if status:
        return status & 0xFF
    # 6. enable firmware access
    status |= _wr_seq(p, ((0x000E, 0x01), (0x7FFF, 0x02), (0x0003, 0x0D), (0x7FFF, 0x01)))
    status |= _poll_for_answer(p_dev, 1, 0, 0x21, 0x10, 0x10)
    if status:
        return status & 0xFF
    status |= WrByte(p, 0x7FFF, 0x00)
    # 7. host access to GO1, power-on status
    status |= _wr_seq(p, ((0x000C, 0x01), (0x7FFF, 0x00)) + SEQ_POWER_ON)
    # 8. wake up the MCU
    status |= _wr_seq(p, ((0x7FFF, 0x00), (0x000C, 0x00), (0x7FFF, 0x01), (0x0020, 0x07),
                          (0x0020, 0x06)))
    # 9. firmware download
    fw = buffers.VL53L5CX_FIRMWARE
    for page, base, size in FW_WINDOWS:
        status |= WrByte(p, 0x7FFF, page)
        status |= WrMulti(p, 0x0000, memoryview(fw)[base:base + size], size)
    status |= WrByte(p, 0x7FFF, 0x01)
    # 10. check the download
    status |= _wr_seq(p, ((0x7FFF, 0x02), (0x0003, 0x0D), (0x7FFF, 0x01)))
    status |= _poll_for_answer(p_dev, 1, 0, 0x21, 0x10, 0x10)
    if status:
        return status & 0xFF
    status |= _wr_seq(p, ((0x7FFF, 0x00), (0x000C, 0x01)))
    # 11. reset the MCU and wait for the firmware boot
    status |= WrByte(p, 0x7FFF, 0x00)
    status |= _wr_seq(p, SEQ_MCU_RESET)
    status |= _poll_for_answer(p_dev, 1, 0, 0x06, 0xFF, 0x00)
    if status:
        return status & 0xFF
    status |= WrByte(p, 0x7FFF, 0x02)
    # 12. NVM -> offset data
    status |= WrMulti(p, 0x2FD8, buffers.VL53L5CX_GET_NVM_CMD, len(buffers.VL53L5CX_GET_NVM_CMD))
    status |= _poll_for_answer(p_dev, 4, 0, VL53L5CX_UI_CMD_STATUS, 0xFF, 2)
    status |= RdMulti(p, VL53L5CX_UI_CMD_START, p_dev.temp_buffer, VL53L5CX_NVM_DATA_SIZE)
    p_dev.offset_data[:] = p_dev.temp_buffer[0:VL53L5CX_OFFSET_BUFFER_SIZE]
    # 13-14. offset and crosstalk for 4x4
    status |= _send_offset_data(p_dev, VL53L5CX_RESOLUTION_4X4)
    p_dev.xtalk_data[:] = p_dev.default_xtalk[:VL53L5CX_XTALK_BUFFER_SIZE]
    status |= _send_xtalk_data(p_dev, VL53L5CX_RESOLUTION_4X4)
    # 15. default configuration
    cfg = p_dev.default_configuration
    status |= WrMulti(p, 0x2C34, cfg, len(cfg))
    status |= _poll_for_answer(p_dev, 4, 1, VL53L5CX_UI_CMD_STATUS, 0xFF, 0x03)
    # 16. pipe control, single range
    pipe_ctrl = bytes([VL53L5CX_NB_TARGET_PER_ZONE, 0x00, 0x01, 0x00])
    status |= vl53l5cx_dci_write_data(p_dev, pipe_ctrl, VL53L5CX_DCI_PIPE_CONTROL, 4)
    status |= vl53l5cx_dci_write_data(p_dev, struct.pack("<I", 1), VL53L5CX_DCI_SINGLE_RANGE, 4)
    return status & 0xFF


# ---- settings -------------------------------------------------------------------------------

def vl53l5cx_get_resolution(p_dev: VL53L5CX_Configuration) -> tuple[int, int]:
    """(status, b0 * b1 of ZONE_CONFIG)."""
    status, z = vl53l5cx_dci_read_data(p_dev, VL53L5CX_DCI_ZONE_CONFIG, 8)
    return status, z[0] * z[1]


def vl53l5cx_set_resolution(p_dev: VL53L5CX_Configuration, resolution: int) -> int:
    """DSS_CONFIG and ZONE_CONFIG read-modify-write, then offset and crosstalk re-uploads."""
    if resolution == VL53L5CX_RESOLUTION_4X4:
        dss, zone = (64, 64, 4), (4, 4, 8, 8)
    elif resolution == VL53L5CX_RESOLUTION_8X8:
        dss, zone = (16, 16, 1), (8, 8, 4, 4)
    else:
        return VL53L5CX_STATUS_INVALID_PARAM
    status, d = vl53l5cx_dci_read_data(p_dev, VL53L5CX_DCI_DSS_CONFIG, 16)
    d[0x04], d[0x06], d[0x09] = dss
    status |= vl53l5cx_dci_write_data(p_dev, d, VL53L5CX_DCI_DSS_CONFIG, 16)
    st, z = vl53l5cx_dci_read_data(p_dev, VL53L5CX_DCI_ZONE_CONFIG, 8)
    status |= st
    z[0x00], z[0x01], z[0x04], z[0x05] = zone
    status |= vl53l5cx_dci_write_data(p_dev, z, VL53L5CX_DCI_ZONE_CONFIG, 8)
    status |= _send_offset_data(p_dev, resolution)
    status |= _send_xtalk_data(p_dev, resolution)
    return status & 0xFF


def vl53l5cx_set_ranging_frequency_hz(p_dev: VL53L5CX_Configuration, frequency_hz: int) -> int:
    """FREQ_HZ byte 1 (no host-side range check in this ULD version)."""
    return vl53l5cx_dci_replace_data(p_dev, VL53L5CX_DCI_FREQ_HZ, 4,
                                     bytes([frequency_hz & 0xFF]), 0x01)


def vl53l5cx_get_ranging_frequency_hz(p_dev: VL53L5CX_Configuration) -> tuple[int, int]:
    """(status, FREQ_HZ byte 1)."""
    status, f = vl53l5cx_dci_read_data(p_dev, VL53L5CX_DCI_FREQ_HZ, 4)
    return status, f[0x01]


# ---- ranging --------------------------------------------------------------------------------

def vl53l5cx_start_ranging(p_dev: VL53L5CX_Configuration) -> int:
    """Output list/config/enables, xshut bypass, start command (section 8)."""
    status, resolution = vl53l5cx_get_resolution(p_dev)
    p_dev.data_read_size = 0
    p_dev.streamcount = 255
    words = [START_BH]
    size = 0
    for idx, typ, fixed in OUTPUTS:
        if fixed is not None:
            words.append(idx << 16 | fixed << 4 | typ)
            size += fixed
        else:
            n = resolution if 0x54D0 <= idx < 0x54D0 + 960 else \
                resolution * VL53L5CX_NB_TARGET_PER_ZONE
            words.append(idx << 16 | n << 4 | typ)
            size += typ * n if typ > 1 else n
    size += 4 * len(words) + 20
    p_dev.data_read_size = size
    status |= vl53l5cx_dci_write_data(p_dev, struct.pack("<12I", *words),
                                      VL53L5CX_DCI_OUTPUT_LIST, 48)
    status |= vl53l5cx_dci_write_data(p_dev, struct.pack("<II", size, len(words) + 1),
                                      VL53L5CX_DCI_OUTPUT_CONFIG, 8)
    status |= vl53l5cx_dci_write_data(p_dev, struct.pack("<4I", *OUTPUT_BH_ENABLE),
                                      VL53L5CX_DCI_OUTPUT_ENABLES, 16)
    p = p_dev.platform
    status |= _wr_seq(p, ((0x7FFF, 0x00), (0x0009, 0x05), (0x7FFF, 0x02)))
    status |= WrMulti(p, VL53L5CX_UI_CMD_END - 3, bytes([0x00, 0x03, 0x00, 0x00]), 4)
    status |= _poll_for_answer(p_dev, 4, 1, VL53L5CX_UI_CMD_STATUS, 0xFF, 0x03)
    return status & 0xFF


def vl53l5cx_stop_ranging(p_dev: VL53L5CX_Configuration) -> int:
    """Auto-stop flag check, MCU stop request, wait for bit 7 of 0x0006 (for ever)."""
    p = p_dev.platform
    buf = bytearray(4)
    status = RdMulti(p, 0x2FFC, buf, 4)
    auto_stop_flag = struct.unpack("<I", buf)[0]
    if auto_stop_flag != 0x4FF and p_dev.is_auto_stop_enabled == 0:
        status |= _wr_seq(p, ((0x7FFF, 0x00), (0x0015, 0x16), (0x0014, 0x01)))
        tmp = 0
        timeout = 0
        while not tmp & 0x80:
            st, tmp = RdByte(p, 0x0006)
            status |= st
            status |= WaitMs(p, 10)
            timeout += 1
            if timeout > 500:
                status |= tmp
    status |= _wr_seq(p, ((0x0014, 0x00), (0x0015, 0x00), (0x0009, 0x04), (0x7FFF, 0x02)))
    return status & 0xFF


def vl53l5cx_check_data_ready(p_dev: VL53L5CX_Configuration) -> tuple[int, int]:
    """(status, 1 if a new frame: new stream count, b1 == 5, b2 & 5, b3 & 0x10)."""
    buf = p_dev.temp_buffer
    status = RdMulti(p_dev.platform, 0x0000, buf, 4)
    b0 = buf[0]
    if (b0 != p_dev.streamcount and b0 != 0xFF and buf[1] == 0x05
            and (buf[2] & 0x05) == 0x05 and (buf[3] & 0x10) == 0x10):
        p_dev.streamcount = b0
        return status, 1
    return status, 0


def vl53l5cx_get_ranging_data(p_dev: VL53L5CX_Configuration,
                              p_results: VL53L5CX_ResultsData) -> int:
    """Read the results block, walk its headers, convert units (section 10)."""
    buf = p_dev.temp_buffer
    size = p_dev.data_read_size
    status = RdMulti(p_dev.platform, 0x0000, buf, size)
    p_dev.streamcount = buf[0]
    SwapBuffer(buf, size)
    i = 16
    raw: dict[int, tuple[int, int]] = {}
    while i < size:
        h = buf[i] | buf[i + 1] << 8 | buf[i + 2] << 16 | buf[i + 3] << 24
        typ = h & 0xF
        bsize = (h >> 4) & 0xFFF
        idx = h >> 16
        msize = typ * bsize if 1 < typ < 0xD else bsize
        raw[idx] = (i + 4, bsize)
        i += msize + 4
    r = p_results
    if IDX_METADATA in raw:
        t = buf[raw[IDX_METADATA][0] + 8]
        r.silicon_temp_degc = t - 256 if t & 0x80 else t
    for idx, fmt, attr in ((IDX_AMBIENT, "I", "ambient_per_spad"),
                           (IDX_SPADS, "I", "nb_spads_enabled"),
                           (IDX_NB_TARGETS, "B", "nb_target_detected"),
                           (IDX_SIGNAL, "I", "signal_per_spad"),
                           (IDX_SIGMA, "H", "range_sigma_mm"),
                           (IDX_DISTANCE, "h", "distance_mm"),
                           (IDX_REFLECTANCE, "B", "reflectance"),
                           (IDX_STATUS, "B", "target_status")):
        if idx in raw:
            off, n = raw[idx]
            n = min(n, 64)
            getattr(r, attr)[0:n] = struct.unpack_from(f"<{n}{fmt}", buf, off)
    if IDX_MOTION in raw:
        off, n = raw[IDX_MOTION]
        r.motion_indicator = bytes(buf[off:off + n])
    ambient, signal, sigma = r.ambient_per_spad, r.signal_per_spad, r.range_sigma_mm
    distance, nb_targets, target_status = r.distance_mm, r.nb_target_detected, r.target_status
    for z in range(64):
        ambient[z] //= 2048
        signal[z] //= 2048
        sigma[z] //= 128
        d = distance[z]
        distance[z] = d // 4 if d > 0 else 0  # C's d / 4, clamped at 0 (a negative gives <= 0)
        if nb_targets[z] == 0:
            target_status[z] = 255
    return status & 0xFF

"""The camera module as the esp32-camera driver sees it: an OV2640 streaming frames from the world.

What CameraService configures (svc-vision.md section 3.2): grayscale (or RGB565) QQVGA, two
frame buffers in PSRAM, grab-latest. Frames complete at a fixed sensor interval from the end of
init; `fb_get` hands out the newest completed frame not yet delivered (older ones are dropped),
or waits for the next one; with both buffers held it waits for a return, and gives up after the
driver's 4 s timeout. A frame shows the world when the driver hands it out (the world's camera
state is kept with the buffer), but its pixels are rendered lazily, on the first read of the
buffer, so frames nobody reads cost no rendering (and a consumer that reads 20 ms into its
processing still sees the frame it was given). `set_reg(0x112, 0xFF, 0x80)` (COM7 soft reset
through the bank select) stops the stream until the next init.

Timing figures are estimates for the OV2640 at 24 MHz XCLK (datasheet: 30 fps at CIF and below
at 24 MHz with the default PLL; esp32-camera's grayscale QQVGA): the spec's emulation note asks
for 15-30 fps; 15 fps is used, the bottom of that range, as AEC is off and exposure stays at the
power-on value. Init covers the SCCB probe and the ~20 register-table writes of esp_camera_init.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

OV2640_PID = 0x26
FRAME_INTERVAL_NS = 66_666_667  # 15 fps (estimate, see the module docstring)
FIRST_FRAME_NS = 2 * FRAME_INTERVAL_NS  # the first frames after init are dropped by the driver
INIT_NS = 120_000_000  # esp_camera_init: SCCB probe, register tables, DMA set-up (estimate)
FB_COUNT_MAX = 2
FB_GET_TIMEOUT_NS = 4_000_000_000
FRAME_SIZES = {"QQVGA": (160, 120), "QVGA": (320, 240), "VGA": (640, 480), "SVGA": (800, 600)}


@dataclass
class Frame:
    """One frame buffer: size, format, capture time; pixels rendered on first access."""

    width: int
    height: int
    format: str
    t_ns: int
    index: int
    _sensor: Any = field(repr=False)
    _buf: bytes | None = field(default=None, repr=False)
    _at: Any = field(default=None, repr=False)  # the world's camera state when taken

    @property
    def buf(self) -> bytes:
        """The frame bytes (grayscale: width x height, row-major, true view)."""
        if self._buf is None:
            self._buf = self._sensor.render(self)
        return self._buf

    @property
    def len(self) -> int:
        """Byte length of the buffer."""
        bpp = 2 if self.format == "RGB565" else 1
        return self.width * self.height * bpp


class OV2640:
    """The camera sensor and the driver's frame-buffer queue, fed by the world's renders."""

    def __init__(self, world: Any) -> None:
        self.world = world
        self.initialised = False
        self.width, self.height, self.format = 160, 120, "GRAYSCALE"
        self.t0_ns = 0
        self.delivered = -1
        self.held = 0
        self.hmirror = False
        self.regs: dict[int, int] = {}
        self.inits = 0
        self.frames_rendered = 0
        self.pid = OV2640_PID
        self.init_ns = INIT_NS

    def init(self, pixel_format: str, frame_size: str, fb_count: int, t_ns: int) -> bool:
        """Configure and start streaming; frames complete from t_ns + FIRST_FRAME_NS on."""
        if frame_size not in FRAME_SIZES or pixel_format not in ("GRAYSCALE", "RGB565", "JPEG"):
            return False
        self.width, self.height = FRAME_SIZES[frame_size]
        self.format = pixel_format
        self.fb_count = max(1, min(FB_COUNT_MAX, fb_count))
        self.t0_ns = t_ns + FIRST_FRAME_NS
        self.delivered = -1
        self.held = 0
        self.initialised = True
        self.inits += 1
        return True

    def deinit(self) -> None:
        """Stop the stream and free the buffers."""
        self.initialised = False
        self.held = 0

    def newest_index(self, t_ns: int) -> int:
        """Index of the newest frame completed at t_ns (-1: none yet)."""
        if t_ns < self.t0_ns:
            return -1
        return (t_ns - self.t0_ns) // FRAME_INTERVAL_NS

    def next_ready_ns(self, t_ns: int) -> int | None:
        """When fb_get at t_ns can return (t_ns itself if a frame is ready); None: never."""
        if not self.initialised:
            return None
        if self.held >= self.fb_count:
            return None  # both buffers with the application: only a return frees one
        n = self.newest_index(t_ns)
        if n > self.delivered:
            return t_ns
        return self.t0_ns + (self.delivered + 1) * FRAME_INTERVAL_NS

    def take(self, t_ns: int) -> Frame | None:
        """The newest completed frame at t_ns, or None if none is ready."""
        n = self.newest_index(t_ns)
        if not self.initialised or n <= self.delivered or self.held >= self.fb_count:
            return None
        self.delivered = n
        self.held += 1
        w = self.world
        at = None
        if hasattr(w, "camera_state"):
            w.advance_to(t_ns)
            at = w.camera_state()
        return Frame(self.width, self.height, self.format,
                     self.t0_ns + n * FRAME_INTERVAL_NS, n, self, _at=at)

    def give_back(self, fb: Frame) -> None:
        """A frame buffer returned by the application."""
        if self.held > 0:
            self.held -= 1

    def render(self, fb: Frame) -> bytes:
        """The pixels of a frame: the world as it was when the frame was taken."""
        self.frames_rendered += 1
        w = self.world
        if fb._at is not None:
            frame = w.camera_frame(fb.width, fb.height, hmirror=self.hmirror, at=fb._at)
        else:  # a world without camera states: the world seen now
            from emu.kernel import current_kernel
            w.advance_to(current_kernel().now_ns)
            frame = w.camera_frame(fb.width, fb.height, hmirror=self.hmirror)
        if fb.format == "RGB565":
            g = frame.astype("uint16")
            px = ((g >> 3) << 11) | ((g >> 2) << 5) | (g >> 3)
            return px.astype("<u2").tobytes()
        return frame.tobytes()

    def set_reg(self, reg: int, mask: int, value: int) -> int:
        """SCCB register write; 0x112 = 0x80 (COM7 SRST) resets the sensor."""
        self.regs[reg] = value & mask
        if reg == 0x112 and value & 0x80:
            self.initialised = False
        return 0

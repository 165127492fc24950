"""DroidChime: non-blocking audio/LED cues on their own task and 1-slot queue (svc-vision.md 10).

`play(event)` (any task) sets the stop flag and overwrites the queue's single slot, so it cuts
short what is playing and replaces anything pending; `notify_tag_id(id)` (the `cam` task) sends a
per-tag chirp without waiting, at most once every 3 s per id (ids < 16), dropped if the slot is
taken. The `chime` task (core 1, priority 1, 6144 B PSRAM stack) receives a 16-bit word (event
in the high byte, tag id in the low byte), clears the stop flag, locks the LED for the sequence
plus 100 ms, and per step sets the buzzer (duty 0.35; 0 Hz: off) and the LED, then sleeps the
step in slices of at most 10 ms, peeking the queue before each: a set stop flag or a waiting
message ends the sequence. The buzzer is always turned off at the end; the LED keeps the last
step's colour. The sequences are data (`SEQUENCES`, `TAG_NOTES`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from emu.arduino import millis
from emu.freertos import (
    cpu_us,
    pdMS_TO_TICKS,
    pdTRUE,
    portMAX_DELAY,
    vQueueAddToRegistry,
    vTaskDelay,
    xQueueCreate,
    xQueueOverwrite,
    xQueuePeek,
    xQueueReceive,
    xQueueSend,
)
from emu.kernel import current_kernel
from services.config.c_numbers import f32
from services.util.c_float import to_uint32
from services.util.task_util import CreateTaskPSRAM
from services.util.volatile import volatile_field

CHIME_STARTUP, CHIME_CONNECTED, CHIME_DISCONNECTED, CHIME_LOW_BATTERY = 0, 1, 2, 3
CHIME_FOUND_OBJECT, CHIME_CALIB_START, CHIME_CALIB_DONE, CHIME_CALIB_ERROR = 4, 5, 6, 7
CHIME_TAG_ID = 8
EVENT_NAMES = ("STARTUP", "CONNECTED", "DISCONNECTED", "LOW_BATTERY", "FOUND_OBJECT",
               "CALIB_START", "CALIB_DONE", "CALIB_ERROR", "TAG_ID")

STEP_SLICE_MS = 10
LED_LOCK_EXTRA_MS = 100
CHIME_DUTY = 0.35
TAG_CHIRP_GAP_MS = 3000
FOUND_OBJECT_GAP_MS = 6000
TAG_IDS = 16
TAG_F2_RATIO = 1.26
TAG_STEP_MS = (65, 55)
STEP_COST_US = 1.5  # per step: table read, two setter calls, the slice loop set-up (estimate)


@dataclass(frozen=True)
class Step:
    """One step of a sequence: tone (0 Hz = silent), LED colour, duration."""

    hz: int
    rgb: tuple[int, int, int]
    ms: int


def _seq(*steps: tuple[int, tuple[int, int, int] | None, int]) -> tuple[Step, ...]:
    """Steps from (Hz, colour, ms); a silent step's colour is (0, 0, 0)."""
    return tuple(Step(hz, rgb if rgb is not None and hz else (0, 0, 0), ms)
                 for hz, rgb, ms in steps)


SEQUENCES: dict[int, tuple[Step, ...]] = {
    CHIME_STARTUP: _seq((659, (0, 120, 180), 70), (784, (0, 140, 200), 55),
                        (988, (0, 140, 200), 55), (0, None, 25), (1319, (60, 120, 255), 85),
                        (0, None, 18), (988, (0, 140, 200), 50), (1568, (60, 120, 255), 140)),
    CHIME_CONNECTED: _seq((784, (0, 180, 50), 60), (988, (0, 200, 60), 55),
                          (1319, (0, 255, 80), 85), (0, None, 18), (1568, (0, 255, 80), 80)),
    CHIME_DISCONNECTED: _seq((880, (200, 100, 0), 80), (784, (180, 70, 0), 75),
                             (659, (200, 30, 0), 100), (0, None, 28), (587, (150, 0, 0), 140)),
    CHIME_LOW_BATTERY: _seq((880, (255, 0, 0), 140), (0, None, 110), (880, (255, 0, 0), 140),
                            (0, None, 110), (880, (255, 0, 0), 140), (0, None, 70)),
    CHIME_FOUND_OBJECT: _seq((1319, (200, 180, 0), 50), (1760, (255, 230, 0), 48),
                             (1319, (200, 180, 0), 38), (0, None, 20), (1760, (255, 230, 0), 55),
                             (2093, (255, 240, 100), 58), (0, None, 22),
                             (1568, (220, 200, 0), 35), (1760, (255, 230, 0), 100)),
    CHIME_CALIB_START: _seq((880, (0, 80, 255), 75), (0, None, 35), (880, (0, 80, 255), 75),
                            (0, None, 35), (1175, (0, 160, 255), 180)),
    CHIME_CALIB_DONE: _seq((784, (0, 180, 50), 65), (988, (0, 200, 60), 65),
                           (1319, (0, 220, 70), 65), (1568, (0, 255, 80), 170)),
    CHIME_CALIB_ERROR: _seq((784, (220, 0, 0), 80), (0, None, 40), (784, (220, 0, 0), 80),
                            (0, None, 40), (587, (140, 0, 0), 180)),
}
"""Every event's steps (svc-vision.md section 10.3, DroidChime.cpp:11-87)."""

TAG_NOTES: tuple[tuple[int, tuple[int, int, int]], ...] = (
    (262, (255, 0, 0)), (330, (255, 80, 0)), (392, (220, 200, 0)), (440, (80, 255, 0)),
    (523, (0, 200, 0)), (659, (0, 255, 180)), (784, (0, 150, 255)), (880, (0, 0, 255)),
    (1047, (100, 0, 255)), (1319, (200, 0, 255)), (1568, (255, 0, 150)), (1760, (255, 255, 255)),
    (2093, (200, 100, 0)), (2637, (150, 180, 0)), (3136, (0, 200, 150)), (3520, (120, 0, 200)),
)
"""Tag chirp note and colour per id 0..15 (DroidChime.cpp:109-134)."""


def tag_chirp(tag_id: int) -> tuple[Step, ...]:
    """Two steps: the note with the colour halved for 65 ms, then note x 1.26 (whole Hz) full."""
    hz, rgb = TAG_NOTES[tag_id]
    half = (rgb[0] >> 1, rgb[1] >> 1, rgb[2] >> 1)
    f2 = to_uint32(f32(f32(hz) * f32(TAG_F2_RATIO)))
    return Step(hz, half, TAG_STEP_MS[0]), Step(f2, rgb, TAG_STEP_MS[1])


def steps_of(word: int) -> tuple[Step, ...]:
    """The steps a queue word plays (an unknown event plays nothing)."""
    event, data = (word >> 8) & 0xFF, word & 0xFF
    if event == CHIME_TAG_ID:
        return tag_chirp(data) if data < TAG_IDS else ()
    return SEQUENCES.get(event, ())


class DroidChime:
    """The cue player: queue, stop flag, per-tag timers and the `chime` task."""

    # volatile bool (DroidChime.h:53): a word, nothing handed off through it (the cue goes
    # through the queue); firmware-locking.md section 5: the race only lets an old sequence
    # run until its next 10 ms chunk
    stop_ = volatile_field(False, name="DroidChime.stop_")

    def __init__(self) -> None:
        self.queue_: Any = None
        self.task: Any = None
        self.actuators: Any = None
        self.tag_ms_ = [0] * TAG_IDS  # per-id chirp timers, 0 at boot
        self.last_found_ms_ = 0
        self.played: list[tuple[int, int, int]] = []  # emulator log: (t_ns, event, data) started
        self.finished: list[tuple[int, int, int]] = []  # (t_ns, event, steps played fully)

    def begin(self, actuators: Any) -> bool:
        """Queue of one 16-bit item and the `chime` task (6144 B PSRAM, priority 1, core 1)."""
        self.actuators = actuators
        self.queue_ = xQueueCreate(1, 2)
        if self.queue_ is None:
            return False
        vQueueAddToRegistry(self.queue_, "DroidChime.queue_")
        out: list[Any] = [None]
        ok = CreateTaskPSRAM(self._task, "chime", 6144, None, 1, 1, out)
        self.task = out[0]
        return ok

    def play(self, event: int, data: int = 0) -> None:
        """Interrupt what plays and replace anything pending (never waits)."""
        if self.queue_ is None:
            return
        self.stop_ = True
        xQueueOverwrite(self.queue_, ((event & 0xFF) << 8) | (data & 0xFF))

    def notify_tag_id(self, tag_id: int) -> None:
        """Per-tag chirp: ids < 16, at most every 3 s per id, dropped if the slot is taken."""
        now = millis()
        if self.queue_ is None or tag_id >= TAG_IDS or now - self.tag_ms_[tag_id] < \
                TAG_CHIRP_GAP_MS:
            return
        self.tag_ms_[tag_id] = now
        xQueueSend(self.queue_, (CHIME_TAG_ID << 8) | tag_id, 0)

    def notify_tag_found(self) -> None:
        """FOUND_OBJECT at most every 6 s (main.cpp never calls it)."""
        now = millis()
        if now - self.last_found_ms_ >= FOUND_OBJECT_GAP_MS:
            self.last_found_ms_ = now
            self.play(CHIME_FOUND_OBJECT)

    def _interrupted(self, buf: list[Any]) -> bool:
        return bool(self.stop_) or xQueuePeek(self.queue_, buf, 0) == pdTRUE

    def _task(self, _arg: Any) -> None:
        buf: list[Any] = [0]
        peek: list[Any] = [0]
        k = current_kernel()
        act = self.actuators
        while True:
            xQueueReceive(self.queue_, buf, portMAX_DELAY)
            word = int(buf[0])
            self.stop_ = False
            steps = steps_of(word)
            self.played.append((k.now_ns, (word >> 8) & 0xFF, word & 0xFF))
            act.lock_led(sum(s.ms for s in steps) + LED_LOCK_EXTRA_MS)
            done = 0
            for step in steps:
                cpu_us(STEP_COST_US)
                if step.hz > 0:
                    act.set_buzzer_tone(step.hz, CHIME_DUTY)
                else:
                    act.buzzer_off()
                act.set_led(*step.rgb)
                left = step.ms
                cut = False
                while left > 0:
                    if self._interrupted(peek):
                        cut = True
                        break
                    chunk = min(STEP_SLICE_MS, left)
                    vTaskDelay(pdMS_TO_TICKS(chunk))
                    left -= chunk
                if cut:
                    break
                done += 1
            act.buzzer_off()
            self.finished.append((k.now_ns, (word >> 8) & 0xFF, done))


__all__ = ["CHIME_CALIB_DONE", "CHIME_CALIB_ERROR", "CHIME_CALIB_START", "CHIME_CONNECTED",
           "CHIME_DISCONNECTED", "CHIME_FOUND_OBJECT", "CHIME_LOW_BATTERY", "CHIME_STARTUP",
           "CHIME_TAG_ID", "DroidChime", "EVENT_NAMES", "SEQUENCES", "Step", "TAG_NOTES",
           "steps_of", "tag_chirp"]

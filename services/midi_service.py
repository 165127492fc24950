"""MidiService: AppleMIDI -> buzzer, LED, servos and motion, polled from loop() (no task).

The mapping (firmware-config.md section 6.2, MidiService.cpp:12-40; svc-motion-odom.md 2.1;
firmware-tasks.md section 6 step 10): channel 1 notes sound the buzzer (monophonic, velocity 0
= note off) with a fixed duty, and pitch bend retunes it; channel 1 CC 30-33 set the LED;
channel 2 CC 20/21/22 set the motion vector, each (v - 64) / 63, zeroed below 0.06 and clamped
to +-1; channel 4 CC 40/41 set servo 1 and 2. `update()` polls the session (every handler runs
in loopTask), retunes the buzzer to a bent note at most every 12 ms and only for a step of at
least 3 Hz, and sends a zero command 350 ms after the last motion CC. The handlers write the
motion command with no lock (H5) and the actuators from loopTask (H17).

The network session is a stub (emu/midi_net.py): no RTP-MIDI handshake, the host's messages
arrive at their virtual times. Where the spec is silent (emulation choices): CC 20/21/22 are
longitudinal/lateral/rotational; CC 30/31/32 are red/green/blue and CC 33 a brightness for
all three (each 0..127 -> 0..255 as v * 255 / 127); CC 40/41 map 0..127 to 0..180 degrees;
the bend range is +-2 semitones; a note's frequency is 440 * 2^((n - 69) / 12) rounded to whole
Hz (the LEDC takes whole Hz: the "quantized bend"); the fixed duty is ActuatorService's 0.5;
a note off for another note than the sounding one is ignored.
"""

from __future__ import annotations

from typing import Any

from emu.arduino import Serial, millis
from emu.freertos import cpu_us
from emu.midi_net import CONTROL_CHANGE, NOTE_OFF, NOTE_ON, PITCH_BEND, midi_host
from emu.shared import shared_field
from services.config.c_numbers import f32
from services.config.robot_config import MidiConsts
from services.util.c_float import lroundf

MIDI = MidiConsts()
RETUNE_MIN_MS = 12
RETUNE_MIN_HZ = 3
MOTION_DEADBAND = 0.06
BEND_SEMITONES = 2.0
LED_BRIGHT_CC_FULL = 127
POLL_COST_US = 15.0  # AppleMIDI read: two non-blocking recvfrom on the control/data sockets
MESSAGE_COST_US = 3.0  # per message: RTP-MIDI parse and the handler dispatch


def note_hz(note: int, bend: int = 0) -> int:
    """Whole Hz of ``note`` bent by ``bend`` (-8192..8191 = +-2 semitones)."""
    semis = f32(note - 69 + BEND_SEMITONES * bend / 8192.0)
    return lroundf(f32(440.0 * 2.0 ** (semis / 12.0)))


def cc_axis(value: int) -> float:
    """(v - 64) / 63, zeroed if |.| < 0.06, clamped to +-1."""
    x = f32((value - 64) / 63.0)
    if abs(x) < MOTION_DEADBAND:
        return 0.0
    return max(-1.0, min(1.0, x))


def cc_u8(value: int) -> int:
    """0..127 -> 0..255."""
    return value * 255 // 127


class AppleMidiSession:
    """The AppleMIDI session "BugBot" on UDP 5004 (stub: the host end is emu/midi_net.py)."""

    def __init__(self) -> None:
        self.name = ""
        self.port = 0
        self.started = False
        self.host: Any = None

    def begin(self, name: str, port: int) -> bool:
        """Open the session (no sockets are emulated)."""
        self.name, self.port, self.started = name, port, True
        self.host = midi_host()
        return True

    def read(self) -> list[bytes]:
        """Every MIDI message that has arrived since the last read."""
        if not self.started:
            return []
        host = self.host
        return host.arrived(host.kernel.now_ns)


class MidiService:
    """The handlers and the loop-side timers."""

    last_motion_cc_ms_ = shared_field(0, name="MidiService.lastMotionCcMs_")
    last_led_ms_ = shared_field(0, name="MidiService.lastLedMs_")

    def __init__(self) -> None:
        self.session = AppleMidiSession()
        self.motion: Any = None
        self.actuators: Any = None
        self.started = False
        self.note: int | None = None
        self.bend = 0
        self.sounding_hz = 0
        self.last_retune_ms = 0
        self.axes = [0.0, 0.0, 0.0]
        self.motion_active = False
        self.led = [0, 0, 0]
        self.led_bright = LED_BRIGHT_CC_FULL
        self.messages = 0  # emulator counter: messages handled

    def begin(self, motion: Any, actuators: Any) -> bool:
        """Start the session and print the mapping (MidiService.cpp:48, :73-75)."""
        if motion is None or actuators is None:
            Serial.println("[MIDI] begin failed: missing service pointers")
            return False
        self.motion, self.actuators = motion, actuators
        self.started = self.session.begin(MIDI.session_name, MIDI.udp_port)
        Serial.println("[MIDI] AppleMIDI started")
        Serial.println("[MIDI] Ch1 buzzer note/vel/pitchbend | Ch2 CC20-22 motion | "
                       "Ch3 CC30-33 LED | Ch4 CC40-41 servos")
        Serial.println("[MIDI] Clean-tone mode: fixed duty + quantized bend")
        return self.started

    def last_led_activity_ms(self) -> int:
        """millis() of the last LED CC (0: none yet), for the battery pulse's 20 s quiet time."""
        return int(self.last_led_ms_)

    # ---- loop side ------------------------------------------------------------------------
    def update(self) -> None:
        """Poll the session, retune a bent note, time out MIDI motion (loop() step 10)."""
        if not self.started:
            return
        cpu_us(POLL_COST_US)
        for msg in self.session.read():
            cpu_us(MESSAGE_COST_US)
            self.handle(msg)
        now = millis()
        if self.note is not None:
            target = note_hz(self.note, self.bend)
            if abs(target - self.sounding_hz) >= RETUNE_MIN_HZ and \
                    now - self.last_retune_ms >= RETUNE_MIN_MS:
                self.actuators.set_buzzer_tone(target)
                self.sounding_hz = target
                self.last_retune_ms = now
        if self.motion_active and now - self.last_motion_cc_ms_ >= MIDI.motion_timeout_ms:
            self.motion_active = False
            self.axes = [0.0, 0.0, 0.0]
            self.motion.set_command_vec(0.0, 0.0, 0.0)

    # ---- handlers -------------------------------------------------------------------------
    def handle(self, msg: bytes) -> None:
        """Dispatch one channel message to its handler."""
        self.messages += 1
        status, ch = msg[0] & 0xF0, (msg[0] & 0x0F) + 1
        d1 = msg[1] if len(msg) > 1 else 0
        d2 = msg[2] if len(msg) > 2 else 0
        if status == NOTE_ON:
            self.on_note_on(ch, d1, d2)
        elif status == NOTE_OFF:
            self.on_note_off(ch, d1, d2)
        elif status == CONTROL_CHANGE:
            self.on_control_change(ch, d1, d2)
        elif status == PITCH_BEND:
            self.on_pitch_bend(ch, (d1 | (d2 << 7)) - 8192)

    def on_note_on(self, ch: int, note: int, velocity: int) -> None:
        """Channel 1: the note sounds (velocity 0 is a note off)."""
        if ch != MIDI.buzzer_channel:
            return
        if velocity == 0:
            self.on_note_off(ch, note, 0)
            return
        self.note = note
        hz = note_hz(note, self.bend)
        self.actuators.set_buzzer_tone(hz)
        self.sounding_hz = hz
        self.last_retune_ms = millis()

    def on_note_off(self, ch: int, note: int, _velocity: int) -> None:
        """Channel 1: silence if it is the sounding note."""
        if ch != MIDI.buzzer_channel or note != self.note:
            return
        self.note = None
        self.sounding_hz = 0
        self.actuators.buzzer_off()

    def on_pitch_bend(self, ch: int, bend: int) -> None:
        """Channel 1: remember the bend (the loop retunes)."""
        if ch == MIDI.buzzer_channel:
            self.bend = bend

    def on_control_change(self, ch: int, cc: int, value: int) -> None:
        """Motion (ch 2), LED (ch 1) and servo (ch 4) controllers."""
        if ch == MIDI.motion_channel and cc in MIDI.motion_ccs:
            self.axes[MIDI.motion_ccs.index(cc)] = cc_axis(value)
            self.last_motion_cc_ms_ = millis()
            self.motion_active = True
            self.motion.set_command_vec(*self.axes)
        elif ch == MIDI.led_channel and cc in MIDI.led_ccs:
            i = MIDI.led_ccs.index(cc)
            if i < 3:
                self.led[i] = cc_u8(value)
            else:
                self.led_bright = value
            self.last_led_ms_ = millis()
            k = self.led_bright
            self.actuators.set_led(*(c * k // LED_BRIGHT_CC_FULL for c in self.led))
        elif ch == MIDI.servo_channel and cc in MIDI.servo_ccs:
            deg = f32(value * 180.0 / 127.0)
            if cc == MIDI.servo_ccs[0]:
                self.actuators.set_servo1_deg(deg)
            else:
                self.actuators.set_servo2_deg(deg)


__all__ = ["AppleMidiSession", "MidiService", "cc_axis", "cc_u8", "note_hz"]

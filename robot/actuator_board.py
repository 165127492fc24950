"""The robot's actuator hardware and its MIDI host, as the assembly wires them.

On-chip LEDC (buzzer GPIO7, servos GPIO9/GPIO8) and RMT, the WS2812 on GPIO4 (the board's part
takes its bytes R, G, B: services/drivers/rgb_led_lib.py), and the host end of the AppleMIDI
session that a scenario's ``midi`` timeline entries feed. ``actuator_state`` reads what the
peripherals output, for the emulator's own summary (not firmware output).
"""

from __future__ import annotations

from typing import Any

from devices.ws2812 import WS2812
from emu.ledc import LEDC
from emu.midi_net import MidiHost, midi_bytes
from emu.rmt import RMT
from services.config.robot_config import ROBOT_CONFIG
from services.drivers.rgb_led_lib import BOARD_LED_ORDER

PINS = ROBOT_CONFIG.pins


def wire_actuators(k: Any) -> MidiHost:
    """Put LEDC, RMT, the WS2812 (wired to GPIO4) and the MIDI host into ``k.hw``."""
    ledc, rmt, px = LEDC(), RMT(), WS2812(order=BOARD_LED_ORDER)
    for dev in (ledc, rmt, px):
        dev.attach(k)
    rmt.wire(PINS.rgb_led_data, px.receive)
    midi = MidiHost(k)
    k.hw.update({"ledc": ledc, "rmt": rmt, "ws2812": px, "midi": midi})
    return midi


def inject_midi(midi: MidiHost, command: Any, t_ms: float) -> None:
    """A scenario ``midi`` entry as its message bytes, arriving at ``t_ms``."""
    a = command.bend if command.midi == "pitch_bend" else command.number
    midi.inject(midi_bytes(command.midi, command.channel, a, command.value), at_ms=t_ms)


def actuator_state(hw: dict[str, Any]) -> dict[str, Any]:
    """What the actuators output now: LED colour, buzzer tone, servo pulse widths."""
    ledc, px = hw.get("ledc"), hw.get("ws2812")
    out: dict[str, Any] = {}
    if px is not None:
        out["led_rgb"] = px.rgb
    if ledc is not None:
        hz, duty, _ = ledc.output(PINS.buzzer_pwm)
        out["buzzer_hz"] = round(hz, 1) if duty else 0.0
        out["servo1_us"] = round(ledc.high_us(PINS.servo1_pwm), 1)
        out["servo2_us"] = round(ledc.high_us(PINS.servo2_pwm), 1)
    return out


def actuator_lines(robot: Any) -> list[str]:
    """The run summary's actuator lines: outputs at the end and the cues the chime played."""
    st = actuator_state(robot.kernel.hw)
    if not st:
        return []
    from services.droid_chime import EVENT_NAMES
    buzzer = f"{st['buzzer_hz']:.1f} Hz" if st["buzzer_hz"] else "silent"
    lines = [f"\nActuators at end: LED {st['led_rgb']}, buzzer {buzzer}, servo pulses "
             f"{st['servo1_us']:.1f} / {st['servo2_us']:.1f} us (servo 1 / 2)"]
    fw = robot.kernel.locals.get("firmware")
    if fw is not None:
        counts: dict[str, int] = {}
        for _t, event, _d in fw.chime.played:
            name = EVENT_NAMES[event] if event < len(EVENT_NAMES) else str(event)
            counts[name] = counts.get(name, 0) + 1
        cues = ", ".join(f"{n} x{c}" if c > 1 else n for n, c in counts.items()) or "none"
        lines.append(f"  chime cues: {cues}; MIDI messages handled: {fw.midi.messages}")
    return lines


__all__ = ["actuator_lines", "actuator_state", "inject_midi", "wire_actuators"]

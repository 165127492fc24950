"""The run summary's fault section: each scenario fault, how often it fired, what followed.

A fault the firmware survives silently (a PCA9685 that lost power and is never re-initialised,
an address NACK at boot) is easy to miss in a summary of rates and holds. For each
``[[faults]]`` entry this names its window, how often it fired, the firmware's own Serial lines
from its start to one second after its end, and the effect on the robot: the true path length
after the window, against the same span before it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

AFTER_MS = 1000.0  # Serial lines shown up to this long after a window
MAX_LINES = 4
SAMPLE_MIN_MS = 200.0  # the effect needs this much run after the window (pose samples: 100 ms)


def _window_ms(spec: Any, fault: Any | None) -> tuple[float, float]:
    """(start, end) of a fault in ms: its duration, else up to its last firing."""
    start = float(spec.t_ms)
    if spec.duration_ms is not None:
        return start, start + float(spec.duration_ms)
    fired = getattr(fault, "fired_at_ns", None) or []
    return start, max(start, fired[-1] / 1e6) if fired else start


def _path_mm(samples: Sequence[tuple[float, ...]], lo_ms: float, hi_ms: float) -> float:
    """True path length between two times from the pose samples (t_ms, x, y, ...)."""
    pts = [(s[1], s[2]) for s in samples if lo_ms <= s[0] <= hi_ms]
    return sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in zip(pts, pts[1:], strict=False))


def fault_lines(robot: Any, samples: Sequence[tuple[float, ...]] = ()) -> list[str]:
    """The fault section's lines (none when the scenario has no faults).

    ``samples`` are pose samples ``(t_ms, true x, true y, ...)`` taken during the run (the
    run summary's PoseTrack); without them the effect line is left out.
    """
    specs = robot.scenario.faults
    if not specs:
        return []
    k = robot.kernel
    armed = k.hw.get("faults", [None] * len(specs))
    end_ms = k.now_ns / 1e6
    out = [f"Faults ({len(specs)} in the scenario):"]
    for i, (spec, fault) in enumerate(zip(specs, armed, strict=False)):
        start, stop = _window_ms(spec, fault)
        span = f"{start:.0f}-{stop:.0f} ms" if stop > start else f"at {start:.0f} ms"
        fired = getattr(fault, "fired_at_ns", [])
        if fired:
            when = f"fired {len(fired)} time{'s' if len(fired) != 1 else ''}, first at " \
                   f"{fired[0] / 1e6:.1f} ms, last at {fired[-1] / 1e6:.1f} ms"
        elif start > end_ms:
            when = "after the end of the run"
        else:
            when = "never fired (no matching transaction in its window)"
        out.append(f"  faults[{i}] {spec.device} {spec.kind} {span}: {when}")
        first = fired[0] / 1e6 if fired else start
        lines = [(t / 1e6, line) for t, line in zip(k.log_times, k.log, strict=True)
                 if first <= t / 1e6 <= stop + AFTER_MS and line.strip()]
        if lines:
            out.append(f"    Serial from its first firing to {AFTER_MS / 1000:g} s after its end "
                       f"({len(lines)} lines):")
            out.extend(f"      {t:9.1f} ms  {line[:100]}" for t, line in lines[:MAX_LINES])
            if len(lines) > MAX_LINES:
                out.append(f"      ... {len(lines) - MAX_LINES} more")
        else:
            out.append(f"    Serial: nothing from its first firing to {AFTER_MS / 1000:g} s after "
                       "its end (the firmware logs nothing about it)")
        if samples and end_ms - stop >= SAMPLE_MIN_MS:
            after = _path_mm(samples, stop, end_ms)
            before = _path_mm(samples, max(0.0, start - (end_ms - stop)), start)
            out.append(f"    motion: {after:.0f} mm in the {(end_ms - stop) / 1000:.1f} s after "
                       f"it ({before:.0f} mm in as long before it)")
    return out

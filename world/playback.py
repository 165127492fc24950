"""Open-loop playback of a scenario's motion commands, without the firmware (tests, benchmarks).

Host commands become motor duties the simplest way the firmware could: DriveDir to a vector as
MotionService.setCommand does (svc-motion-odom.md §2.1), then MotionLib's mix. No slew limit,
heading hold or field-centric rotation: this is a stand-in for exercising the world alone.
"""

from __future__ import annotations

from collections.abc import Callable

from world.drive import mix
from world.scenario import ControlCommand, Scenario, VectorCommand
from world.world import World

# DriveDir value -> (long, lat, rot) per unit speed; values >= 7 change nothing
DIR_VECTORS: dict[int, tuple[float, float, float]] = {
    0: (0, 0, 0), 1: (1, 0, 0), 2: (-1, 0, 0), 3: (0, -1, 0), 4: (0, 1, 0), 5: (0, 0, 1),
    6: (0, 0, -1),
}

Duties = tuple[float, float, float, float]


def duty_schedule(scenario: Scenario) -> list[tuple[int, Duties]]:
    """(t_ns, duties) for every motion command of the timeline (text commands are skipped)."""
    out: list[tuple[int, Duties]] = []
    for entry in scenario.timeline:
        cmd = entry.command
        if isinstance(cmd, VectorCommand):
            out.append((entry.t_ns, mix(cmd.long, cmd.lat, cmd.rot)))
        elif isinstance(cmd, ControlCommand) and cmd.dir in DIR_VECTORS:
            s = max(-1.0, min(1.0, cmd.speed))
            long, lat, rot = DIR_VECTORS[cmd.dir]
            out.append((entry.t_ns, mix(long * s, lat * s, rot * s)))
    return out


def play(world: World, until_ns: int | None = None, sample_ns: int | None = None,
         on_sample: Callable[[World], None] | None = None) -> None:
    """Run the world through its scenario's duty schedule, calling `on_sample(world)` every
    `sample_ns` (if given), up to `until_ns` (default: the scenario's duration)."""
    end = world.scenario.duration_ns if until_ns is None else until_ns
    events = duty_schedule(world.scenario)
    samples = range(sample_ns, end + 1, sample_ns) if sample_ns else range(0)
    i = 0
    for t in sorted({t for t, _ in events if t <= end} | set(samples) | {end}):
        world.advance_to(t)
        while i < len(events) and events[i][0] <= t:
            world.set_motor_duties(events[i][1])
            i += 1
        if sample_ns and t % sample_ns == 0 and on_sample is not None:
            on_sample(world)

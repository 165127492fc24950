"""The pymunk space (top view, no gravity) and the integer-nanosecond fixed-step clock."""

from __future__ import annotations

import pymunk

COLLISION_SLOP_MM = 0.1
SOLVER_ITERATIONS = 10


def make_space() -> pymunk.Space:
    """A deterministic 2D space in mm: no gravity, no damping, no sleeping."""
    space = pymunk.Space()
    space.gravity = (0.0, 0.0)
    space.damping = 1.0
    space.iterations = SOLVER_ITERATIONS
    space.collision_slop = COLLISION_SLOP_MM
    return space


class StepClock:
    """Virtual time of the physics in whole fixed steps, kept as integer nanoseconds."""

    def __init__(self, step_ns: int, t_ns: int = 0) -> None:
        if step_ns <= 0:
            raise ValueError(f"step_ns must be positive, got {step_ns}")
        self.step_ns = step_ns
        self.t_ns = t_ns

    @property
    def dt_s(self) -> float:
        """Step length in seconds (for pymunk)."""
        return self.step_ns / 1e9

    def steps_until(self, t_ns: int) -> int:
        """Number of whole steps from now that end at or before `t_ns` (0 if in the past)."""
        return max(0, (t_ns - self.t_ns) // self.step_ns)

    def tick(self, n: int = 1) -> None:
        """Advance by `n` steps."""
        self.t_ns += n * self.step_ns

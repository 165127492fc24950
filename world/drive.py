"""The drive plant: four signed motor duties to a body twist, imprecise as the real drive.

world-robot.md: twist = pseudo-inverse of MotionLib's 4x3 mix applied to the wheel efforts, with
per-wheel gains (drawn per run), translation<->rotation coupling, vibration noise and a
first-order lag; full command is 0.5 m/s and 3.0 rad/s. Twists here are normalised
(L forward +, T right +, R counter-clockwise +) until `step` scales them to body velocities.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from world.scenario import DriveSpec

# MotionLib.drive (svc-motion-odom.md §3.4): rows BR, FR, BL, FL; columns L, T, R
MIX = np.array([[+1, +1, +1], [-1, +1, -1], [+1, -1, -1], [-1, -1, +1]], dtype=float)
UNMIX = np.linalg.pinv(MIX)  # 3x4, equals MIX.T / 4
MOTORS = ("BR", "FR", "BL", "FL")
CROSS_TERMS = ((2, 0), (2, 1), (0, 2), (1, 2))  # (out, in) pairs: L>R, T>R, R>L, R>T
NOISE_BLOCK = 256  # control steps of vibration noise drawn at once
REST = 1e-6  # normalised lag state snapped to zero once the motors are off


def mix(long: float, lat: float, rot: float) -> tuple[float, float, float, float]:
    """MotionLib's forward mix with its down-scaling (reference for tests and benchmarks)."""
    clamp = [max(-1.0, min(1.0, v)) for v in (long, lat, rot)]
    d = MIX @ np.array(clamp)
    k = 1.0 / max(1.0, float(np.max(np.abs(d))))
    return tuple(0.0 if abs(v) < 0.02 else float(v) * k for v in d)  # type: ignore[return-value]


def effort_twist(duties: Sequence[float], gains: Sequence[float] = (1, 1, 1, 1),
                 coupling: np.ndarray | None = None) -> np.ndarray:
    """Normalised twist (L, T, R) the wheel efforts produce, before noise and lag."""
    twist = UNMIX @ (np.asarray(gains, float) * np.asarray(duties, float))
    return twist if coupling is None else coupling @ twist


class DriveModel:
    """Per-run draw of the imperfections and the per-step twist of the body."""

    def __init__(self, spec: DriveSpec, seed: int, step_ns: int) -> None:
        self.spec = spec
        rng = np.random.default_rng([seed, 0xD21FE])
        draw_gains = rng.uniform(spec.gain_min, spec.gain_max, 4)
        draw_cross = rng.uniform(-spec.coupling, spec.coupling, 4)
        self._noise_rng = np.random.default_rng([seed, 0x0B1B])
        if spec.gains is not None:
            draw_gains = np.array(spec.gains)
        if spec.cross_terms is not None:
            draw_cross = np.array(spec.cross_terms)
        if not spec.variation:
            draw_gains, draw_cross = np.ones(4), np.zeros(4)
        self.gains: tuple[float, ...] = tuple(float(g) for g in draw_gains)
        coupling = np.eye(3)
        for (out, inp), value in zip(CROSS_TERMS, draw_cross, strict=True):
            coupling[out, inp] = value
        self.coupling = coupling
        self.vibration = spec.vibration if spec.variation else 0.0
        control_ns = round(spec.control_step_ms * 1_000_000)
        self._control_ns = control_ns
        self._alpha = 1.0 - (1.0 - spec.lag) ** (step_ns / control_ns)
        self._scale = (spec.linear_speed_mm_s, -spec.linear_speed_mm_s, spec.yaw_rate_rad_s)
        self.duties: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
        self._target = (0.0, 0.0, 0.0)
        self._active = self._vibrating = False
        self.state = [0.0, 0.0, 0.0]  # lagged normalised twist
        self._noise = (0.0, 0.0, 0.0)
        self._noise_block = np.zeros((0, 3))
        self._noise_next = 0  # index into the block
        self._noise_step = -1  # control step the current noise belongs to

    def set_duties(self, duties: Sequence[float]) -> None:
        """New signed motor duties (BR, FR, BL, FL), each clipped to [-1, 1]."""
        if len(duties) != 4:
            raise ValueError(f"expected 4 duties (BR, FR, BL, FL), got {len(duties)}")
        clipped = tuple(max(-1.0, min(1.0, float(d))) for d in duties)
        if any(math.isnan(d) for d in clipped):
            raise ValueError(f"duty is NaN: {duties!r}")
        self.duties = clipped  # type: ignore[assignment]
        t = effort_twist(clipped, self.gains, self.coupling)
        self._target = (float(t[0]), float(t[1]), float(t[2]))
        self._active = any(clipped)
        self._vibrating = self._active and self.vibration > 0

    def stop_motion(self) -> None:
        """Forget the lagged motion (the body was placed at rest); the duties stay."""
        self.state = [0.0, 0.0, 0.0]

    @property
    def active(self) -> bool:
        """Any motor driven."""
        return self._active

    @property
    def at_rest(self) -> bool:
        """No drive and no residual motion: stepping would change nothing."""
        return not self._active and not any(self.state)

    def step(self, t_ns: int) -> tuple[float, float, float]:
        """Advance the lag by one physics step starting at `t_ns`; body velocity
        (forward mm/s, left mm/s, CCW rad/s)."""
        tl, tt, tr = self._target
        if self._vibrating:
            control_step = t_ns // self._control_ns
            nl, nt, nr = self._noise if control_step == self._noise_step \
                else self._noise_for(control_step)
            tl, tt, tr = tl + nl, tt + nt, tr + nr
        a, s = self._alpha, self.state
        s0 = s[0] + a * (tl - s[0])
        s1 = s[1] + a * (tt - s[1])
        s2 = s[2] + a * (tr - s[2])
        if not self._active and abs(s0) < REST and abs(s1) < REST and abs(s2) < REST:
            s0 = s1 = s2 = 0.0
        s[0], s[1], s[2] = s0, s1, s2
        k = self._scale
        return s0 * k[0], s1 * k[1], s2 * k[2]

    def _noise_for(self, control_step: int) -> tuple[float, float, float]:
        """Vibration noise, held for one control step, drawn in blocks from the seeded stream."""
        if control_step != self._noise_step:
            if self._noise_next >= len(self._noise_block):
                self._noise_block = self._noise_rng.normal(0.0, self.vibration, (NOISE_BLOCK, 3))
                self._noise_next = 0
            row = self._noise_block[self._noise_next]
            self._noise_next += 1
            self._noise = (float(row[0]), float(row[1]), float(row[2]))
            self._noise_step = control_step
        return self._noise

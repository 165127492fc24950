"""TB6612FNG H-bridges fed by PCA9685 channels: IN1/IN2/PWM truth table -> signed motor duties.

Channel map (svc-motion-odom.md section 3.1, dev-pca9685.md section 6), motor order BR, FR, BL, FL:
BR = PWM 7 / IN1 5 / IN2 6, FR = 1 / 4 / 2, BL = 8 / 12 / 9, FL = 15 / 13 / 14.
Truth table (TB6612FNG): IN1 H, IN2 L = CW (drive during PWM high, short brake during low), so the
average is +duty; L, H = CCW, -duty; L, L = stop (outputs off, coast), 0; H, H = short brake, 0.
A logic input is H when its channel's duty is at least 1/2. Changes go to
`world.set_motor_duties((br, fr, bl, fl))` after `world.advance_to(t)`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from devices.pca9685 import PCA9685

MOTOR_NAMES = ("BR", "FR", "BL", "FL")
MOTOR_CHANNELS = ((7, 5, 6), (1, 4, 2), (8, 12, 9), (15, 13, 14))   # (PWM, IN1, IN2)
# (IN1, IN2) -> (mode, sign)
TRUTH_TABLE = {(1, 0): ("cw", 1), (0, 1): ("ccw", -1), (0, 0): ("stop", 0), (1, 1): ("brake", 0)}


class TB6612:
    """Four H-bridge channels decoded from a PCA9685's outputs into signed duties for the world."""

    def __init__(self, pca: PCA9685, world: Any = None,
                 channels: tuple[tuple[int, int, int], ...] = MOTOR_CHANNELS,
                 on_change: Callable[[tuple[float, ...], int], None] | None = None) -> None:
        self.pca = pca
        self.world = world
        self.channels = channels
        self.on_change = on_change
        self.enabled = True
        self.duties: tuple[float, ...] = (0.0,) * len(channels)
        self.modes: tuple[str, ...] = ("stop",) * len(channels)
        pca.add_listener(self._on_pwm)

    def decode(self) -> tuple[tuple[float, ...], tuple[str, ...]]:
        """Signed duties and bridge modes from the PCA9685 outputs now."""
        out = self.pca.outputs
        duties = []
        modes = []
        for pwm, in1, in2 in self.channels:
            key = (1 if out[in1][0] >= 0.5 else 0, 1 if out[in2][0] >= 0.5 else 0)
            mode, sign = TRUTH_TABLE[key]
            modes.append(mode)
            duties.append(sign * out[pwm][0] if self.enabled else 0.0)
        return tuple(duties), tuple(modes)

    def set_enabled(self, on: bool, t_ns: int | None = None) -> None:
        """Standby / motor supply (follows the system rail)."""
        self.enabled = on
        self._push(self.pca.now() if t_ns is None else t_ns)

    def _on_pwm(self, ch: int, duty: float, level: int | None, t_ns: int) -> None:
        self._push(t_ns)

    def _push(self, t_ns: int) -> None:
        duties, modes = self.decode()
        self.modes = modes
        if duties == self.duties:
            return
        self.duties = duties
        k = self.pca.kernel
        if k is not None:
            k.event("motor", duties=duties, modes=modes, t_ns=t_ns)
        if self.world is not None:
            self.world.advance_to(t_ns)
            self.world.set_motor_duties(duties)
        if self.on_change is not None:
            self.on_change(duties, t_ns)

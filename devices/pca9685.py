"""NXP PCA9685 16-channel PWM controller at 0x40 (+ LED All-Call 0x70), register level.

dev-pca9685.md: control-register pointer with MODE1.AI auto-increment and its wrap rules (past
0x45 to 0x00; 0xFA..0xFE then 0x00), reserved registers NACKed, PRE_SCALE writable only in
SLEEP, 25 MHz oscillator with its 500 us start-up before RESTART, the RESTART flag (set by a sleep
while PWM runs, cleared by writing 1 or by a PWM write + STOP), full-ON/full-OFF bits with
full-OFF winning, read-only bits 7:5 of the _H registers, ALL_LED registers, INVRT. Outputs are
recomputed at the STOP of every write (MODE2.OCH = 0) and published per channel as
(duty, level) to listeners and to `k.event("pwm", ...)`, so they can be dumped as VCD signals.
"""

from __future__ import annotations

from collections.abc import Callable

from devices.i2c_bus import I2CDevice
from devices.regs import Reg, RegisterFile

PCA9685_ADDR = 0x40
ALLCALL_ADDR = 0x70
OSC_HZ = 25_000_000
OSC_STARTUP_NS = 500_000
MODE1, MODE2, PRE_SCALE = 0x00, 0x01, 0xFE
RESTART, AI, SLEEP, ALLCALL = 0x80, 0x20, 0x10, 0x01
INVRT, OUTDRV = 0x10, 0x04
LED0 = 0x06
ALL_LED = 0xFA

REGS = (
    Reg(0x00, "MODE1", 0x11),
    Reg(0x01, "MODE2", 0x04, mask=0x1F),
    Reg(0x02, "SUBADR1", 0xE2),
    Reg(0x03, "SUBADR2", 0xE4),
    Reg(0x04, "SUBADR3", 0xE8),
    Reg(0x05, "ALLCALLADR", 0xE0),
    *(r for n in range(16) for r in (
        Reg(LED0 + 4 * n, f"LED{n}_ON_L", 0x00),
        Reg(LED0 + 4 * n + 1, f"LED{n}_ON_H", 0x00, mask=0x1F),
        Reg(LED0 + 4 * n + 2, f"LED{n}_OFF_L", 0x00),
        Reg(LED0 + 4 * n + 3, f"LED{n}_OFF_H", 0x10, mask=0x1F),
    )),
    Reg(0xFA, "ALL_LED_ON_L", 0x00, "W"),
    Reg(0xFB, "ALL_LED_ON_H", 0x00, "W"),
    Reg(0xFC, "ALL_LED_OFF_L", 0x00, "W"),
    Reg(0xFD, "ALL_LED_OFF_H", 0x00, "W"),
    Reg(0xFE, "PRE_SCALE", 0x1E),
    Reg(0xFF, "TestMode", 0x00),
)
_VALID = frozenset([*range(0x00, 0x46), *range(0xFA, 0x100)])
_H_MASK = 0x1F


def next_reg(p: int) -> int:
    """Auto-increment with the PCA9685 wrap rules."""
    if p == 0x45 or p >= 0xFE:
        return 0x00
    return p + 1


ChannelListener = Callable[[int, float, "int | None", int], None]


class PCA9685(I2CDevice):
    """Register-level PCA9685 with per-channel outputs."""

    name = "pca9685"

    def __init__(self, clock: Callable[[], int] | None = None, *, address: int = PCA9685_ADDR,
                 allcall: int = ALLCALL_ADDR, osc_hz: int = OSC_HZ) -> None:
        super().__init__(clock)
        self.addresses = (address, allcall)
        self.address = address
        self.allcall = allcall
        self.osc_hz = osc_hz
        self.regs = RegisterFile(REGS)
        self.listeners: list[ChannelListener] = []
        self.restart_violations = 0
        self.outputs: list[tuple[float, int | None]] = [(0.0, 0)] * 16
        self.power_on_reset(0)

    def power_on_reset(self, t_ns: int) -> None:
        """POR: reset values, all channels full-OFF, asleep."""
        self.regs.reset()
        self.ptr = 0
        self._restart_flag = False
        self._halted = False
        self._osc_ready = t_ns
        self._fresh = False
        self._update(t_ns)

    def on_power_off(self, t_ns: int) -> None:
        """Supply lost: every output low."""
        self._fresh = False
        self._publish([(0.0, 0)] * 16, t_ns)

    def add_listener(self, fn: ChannelListener) -> None:
        """fn(channel, duty, level or None while toggling, t_ns) on every output change."""
        self.listeners.append(fn)

    # ---- derived state ------------------------------------------------------------------------
    @property
    def mode1(self) -> int:
        """MODE1 as read back."""
        return self.regs.values[MODE1]

    @property
    def prescale(self) -> int:
        """PRE_SCALE register."""
        return self.regs.values[PRE_SCALE]

    @property
    def pwm_hz(self) -> float:
        """Output frequency f_osc / (4096 (prescale + 1))."""
        return self.osc_hz / (4096 * (self.prescale + 1))

    @property
    def period_ns(self) -> float:
        """PWM period in ns."""
        return 1e9 / self.pwm_hz

    def counts(self, ch: int) -> tuple[int, int, bool, bool]:
        """(ON, OFF, full_on, full_off) of a channel."""
        v = self.regs.values
        b = LED0 + 4 * ch
        return ((v[b + 1] & 0x0F) << 8 | v[b], (v[b + 3] & 0x0F) << 8 | v[b + 2],
                bool(v[b + 1] & 0x10), bool(v[b + 3] & 0x10))

    def channel(self, ch: int) -> tuple[float, int | None]:
        """(duty 0..1, static level or None while PWM-ing) of channel ch."""
        return self.outputs[ch]

    def _channel_out(self, ch: int, inv: bool) -> tuple[float, int | None]:
        v = self.regs.values
        b = LED0 + 4 * ch
        if v[b + 3] & 0x10:
            duty = 0.0
        elif v[b + 1] & 0x10:
            duty = 1.0
        else:
            duty = ((((v[b + 3] & 0x0F) << 8 | v[b + 2]) - ((v[b + 1] & 0x0F) << 8 | v[b]))
                    % 4096) / 4096.0
        if inv:
            duty = 1.0 - duty
        return duty, 0 if duty == 0.0 else 1 if duty == 1.0 else None

    def _compute(self, channels: range | list[int] | None = None) -> list[tuple[float, int | None]]:
        v = self.regs.values
        if not self.powered or v[MODE1] & SLEEP or self._halted:
            return [(0.0, 0)] * 16
        inv = bool(v[MODE2] & INVRT)
        if channels is None:
            return [self._channel_out(ch, inv) for ch in range(16)]
        out = list(self.outputs)
        for ch in channels:
            out[ch] = self._channel_out(ch, inv)
        return out

    def _any_pwm(self) -> bool:
        return any(d > 0.0 for d, _ in self.outputs)

    def _update(self, t: int, channels: range | list[int] | None = None) -> None:
        self._publish(self._compute(channels), t)

    def _publish(self, new: list[tuple[float, int | None]], t: int) -> None:
        old = self.outputs
        if new == old:
            return
        self.outputs = new
        k = self.kernel
        if k is not None:  # the event only matters to a monitor handling events (a fake: any)
            wants = getattr(k, "wants_events", None)
            if not (wants if wants is not None else getattr(k, "monitors", True)):
                k = None
        for ch in range(16):
            if new[ch] != old[ch]:
                duty, level = new[ch]
                if k is not None:
                    k.event("pwm", chip=self.name, ch=ch, duty=duty, level=level, t_ns=t)
                for fn in self.listeners:
                    fn(ch, duty, level, t)

    # ---- bus side ---------------------------------------------------------------------------
    def i2c_present(self, addr: int, t_ns: int) -> bool:
        """0x40 always; the All-Call address while MODE1.ALLCALL = 1."""
        return addr == self.address or bool(self.regs.values[MODE1] & ALLCALL)

    def i2c_write(self, addr: int, data: bytes, t_ns: int) -> int:
        """Control byte then data with AI; outputs latch at the STOP."""
        if not data:
            return 0
        p = data[0]
        if p not in _VALID:
            return 0
        self.ptr = p
        if len(data) == 1:
            return 1
        pwm_written = False
        full = not self._fresh
        touched: list[int] = []
        vals = self.regs.values
        wmask = self.regs.wmask
        for v in data[1:]:
            if LED0 <= p < 0x46:
                pwm_written = True
                ch = (p - LED0) >> 2
                if not touched or touched[-1] != ch:
                    touched.append(ch)
                m = wmask[p]  # _write_reg of an LED register: regs.store(p, v), inline
                vals[p] = (vals[p] & ~m & 0xFF) | (v & m)
            else:
                full = True
                pwm_written = pwm_written or ALL_LED <= p < PRE_SCALE
                self._write_reg(p, v, t_ns)
            if vals[MODE1] & AI:
                p = 0x00 if p == 0x45 or p >= 0xFE else p + 1  # next_reg(p), inlined
        self.ptr = p
        if pwm_written and (self._restart_flag or self._halted):
            self._restart_flag = False
            self._halted = False
            vals[MODE1] &= ~RESTART & 0xFF
            full = True
        self._fresh = True
        self._update(t_ns, None if full else touched)
        return len(data)

    def i2c_read(self, addr: int, n: int, t_ns: int) -> bytes:
        """Read from the control pointer (AI applies)."""
        out = bytearray()
        p = self.ptr
        vals = self.regs.values
        for _ in range(n):
            out.append(0 if ALL_LED <= p < PRE_SCALE else vals[p])
            if vals[MODE1] & AI:
                p = 0x00 if p == 0x45 or p >= 0xFE else p + 1  # next_reg(p), inlined
        self.ptr = p
        return bytes(out)

    def _write_reg(self, p: int, v: int, t: int) -> None:
        vals = self.regs.values
        if p == MODE1:
            old = vals[MODE1]
            new = v & 0x7F
            if new & SLEEP and not old & SLEEP:
                if self._any_pwm():
                    self._restart_flag = True
                    self._halted = True
            elif old & SLEEP and not new & SLEEP:
                self._osc_ready = t + OSC_STARTUP_NS
            if v & RESTART and self._restart_flag:
                if new & SLEEP or t < self._osc_ready:
                    self.restart_violations += 1
                else:
                    self._restart_flag = False
                    self._halted = False
            vals[MODE1] = new | (RESTART if self._restart_flag else 0)
        elif p == PRE_SCALE:
            if vals[MODE1] & SLEEP:
                vals[PRE_SCALE] = v
        elif ALL_LED <= p < PRE_SCALE:
            off = p - ALL_LED
            for ch in range(16):
                self.regs.store(LED0 + 4 * ch + off, v)
        else:
            self.regs.store(p, v)

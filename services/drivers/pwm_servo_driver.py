"""Adafruit PWMServoDriver 3.0.3 on Adafruit BusIO's I2CDevice, on Wire (dev-pca9685.md).

I2CDevice: `begin` probes with an address-only write; `write` is [prefix..., data...] with STOP;
`write_then_read` writes with the stop flag false (arduino-esp32 holds it for the read) and then
`requestFrom`s: one write + repeated START + read transaction. A failed read leaves the buffer
as it was, so `read8(reg)` then returns `reg` itself. PWMServoDriver: reset = MODE1 <- RESTART
+ 10 ms; set_pwm_freq clamps to [1, 3500] Hz, prescale floor(f_osc/(4096 f) + 0.5 - 1) clamped to
[3, 255], the sleep / prescale / wake / 5 ms / RESTART|AI dance; set_pwm writes one 4-byte LED
block; set_pin maps 0 -> full OFF, 4095 -> full ON, else (0, v).
"""

from __future__ import annotations

from typing import Any

from emu.arduino import Wire, delay
from services.config.c_numbers import f32
from services.util.c_float import constrain, to_uint8

PCA9685_MODE1 = 0x00
PCA9685_MODE2 = 0x01
PCA9685_LED0_ON_L = 0x06
PCA9685_PRESCALE = 0xFE
MODE1_ALLCAL = 0x01
MODE1_SLEEP = 0x10
MODE1_AI = 0x20
MODE1_EXTCLK = 0x40
MODE1_RESTART = 0x80
MODE2_OUTDRV = 0x04
MODE2_INVRT = 0x10
PCA9685_I2C_ADDRESS = 0x40
FREQUENCY_OSCILLATOR = 25_000_000
PCA9685_PRESCALE_MIN = 3
PCA9685_PRESCALE_MAX = 255


class Adafruit_I2CDevice:
    """Adafruit BusIO I2C device on a TwoWire."""

    def __init__(self, addr: int, theWire: Any = Wire) -> None:
        self._addr = addr
        self._wire = theWire
        self._begun = False
        self._maxBufferSize = 250

    def begin(self, addr_detect: bool = True) -> bool:
        """Start Wire and (optionally) probe."""
        self._wire.begin()
        self._begun = True
        return self.detected() if addr_detect else True

    def detected(self) -> bool:
        """Address-only write ACKed."""
        if not self._begun and not self.begin():
            return False
        self._wire.beginTransmission(self._addr)
        return self._wire.endTransmission() == 0

    def write(self, buffer: bytes, stop: bool = True, prefix_buffer: bytes = b"") -> bool:
        """One write transaction (prefix, then buffer)."""
        if len(buffer) + len(prefix_buffer) > self._maxBufferSize:
            return False
        w = self._wire
        w.beginTransmission(self._addr)
        if prefix_buffer and w.write(prefix_buffer) != len(prefix_buffer):
            return False
        if w.write(buffer) != len(buffer):
            return False
        return w.endTransmission(stop) == 0

    def read(self, buffer: bytearray, length: int, stop: bool = True) -> bool:
        """requestFrom; false (buffer untouched) unless all bytes came."""
        w = self._wire
        recv = w.requestFrom(self._addr, length, stop)
        if recv != length:
            return False
        for i in range(length):
            buffer[i] = w.read()
        return True

    def write_then_read(self, write_buffer: bytes, read_buffer: bytearray, read_len: int,
                        stop: bool = False) -> bool:
        """Write without STOP, then read (a repeated-start transaction on ESP32)."""
        if not self.write(write_buffer, stop):
            return False
        return self.read(read_buffer, read_len)

    def address(self) -> int:
        """7-bit address."""
        return self._addr


class Adafruit_PWMServoDriver:
    """PCA9685 driver (the calls MotionLib makes)."""

    def __init__(self, addr: int = PCA9685_I2C_ADDRESS, i2c: Any = Wire) -> None:
        self._i2caddr = addr
        self._i2c = i2c
        self.i2c_dev: Adafruit_I2CDevice | None = None
        self._oscillator_freq = 0          # zero-initialised object: never set if begin aborts

    def begin(self, prescale: int = 0) -> bool:
        """Probe, reset, oscillator 25 MHz, 1000 Hz (or external clock prescale)."""
        self.i2c_dev = Adafruit_I2CDevice(self._i2caddr, self._i2c)
        if not self.i2c_dev.begin():
            return False
        self.reset()
        self.set_oscillator_frequency(FREQUENCY_OSCILLATOR)
        if prescale:
            self.set_ext_clk(prescale)
        else:
            self.set_pwm_freq(1000)
        return True

    def reset(self) -> None:
        """MODE1 <- RESTART, then 10 ms."""
        self.write8(PCA9685_MODE1, MODE1_RESTART)
        delay(10)

    def sleep(self) -> None:
        """MODE1 |= SLEEP."""
        awake = self.read8(PCA9685_MODE1)
        self.write8(PCA9685_MODE1, awake | MODE1_SLEEP)
        delay(5)

    def wakeup(self) -> None:
        """MODE1 &= ~SLEEP."""
        sleep = self.read8(PCA9685_MODE1)
        self.write8(PCA9685_MODE1, sleep & ~MODE1_SLEEP & 0xFF)

    def set_ext_clk(self, prescale: int) -> None:
        """Switch to an external clock with the given prescale."""
        oldmode = self.read8(PCA9685_MODE1)
        newmode = (oldmode & ~MODE1_RESTART & 0xFF) | MODE1_SLEEP
        self.write8(PCA9685_MODE1, newmode)
        self.write8(PCA9685_MODE1, newmode | MODE1_EXTCLK)
        self.write8(PCA9685_PRESCALE, prescale)
        delay(5)
        self.write8(PCA9685_MODE1, (newmode & ~MODE1_SLEEP & 0xFF) | MODE1_RESTART | MODE1_AI)

    def set_pwm_freq(self, freq: float) -> None:
        """Prescale for freq (clamped), written through the sleep / wake / RESTART sequence."""
        freq = constrain(freq, 1.0, 3500.0)  # a NaN passes both comparisons, as in C
        prescaleval = f32((self._oscillator_freq / (freq * 4096.0)) + 0.5 - 1)  # float
        prescaleval = constrain(prescaleval, PCA9685_PRESCALE_MIN, PCA9685_PRESCALE_MAX)
        prescale = to_uint8(prescaleval)  # (uint8_t) of a float: NaN -> 0xff, as on the chip
        oldmode = self.read8(PCA9685_MODE1)
        newmode = (oldmode & ~MODE1_RESTART & 0xFF) | MODE1_SLEEP
        self.write8(PCA9685_MODE1, newmode)
        self.write8(PCA9685_PRESCALE, prescale)
        self.write8(PCA9685_MODE1, oldmode)
        delay(5)
        self.write8(PCA9685_MODE1, oldmode | MODE1_RESTART | MODE1_AI)

    def set_output_mode(self, totempole: bool) -> None:
        """MODE2.OUTDRV read-modify-write."""
        oldmode = self.read8(PCA9685_MODE2)
        newmode = oldmode | MODE2_OUTDRV if totempole else oldmode & ~MODE2_OUTDRV & 0xFF
        self.write8(PCA9685_MODE2, newmode)

    def read_prescale(self) -> int:
        """PRE_SCALE register."""
        return self.read8(PCA9685_PRESCALE)

    def set_pwm(self, num: int, on: int, off: int) -> int:
        """One LED block write [reg, on_l, on_h, off_l, off_h]; 0 on success."""
        buf = bytes([PCA9685_LED0_ON_L + 4 * num, on & 0xFF, on >> 8 & 0xFF, off & 0xFF,
                     off >> 8 & 0xFF])
        assert self.i2c_dev is not None
        return 0 if self.i2c_dev.write(buf) else 1

    def set_pin(self, num: int, val: int, invert: bool = False) -> None:
        """0 -> full OFF, 4095 -> full ON, else (0, val); inverted when asked.

        `val` is a uint16_t parameter: a long argument keeps its low 16 bits (lroundf(NaN) =
        0x7fffffff arrives as 0xffff and is clamped to 4095, full ON).
        """
        val = min(int(val) & 0xFFFF, 4095)
        if invert:
            if val == 0:
                self.set_pwm(num, 4096, 0)
            elif val == 4095:
                self.set_pwm(num, 0, 4096)
            else:
                self.set_pwm(num, 0, 4095 - val)
        elif val == 4095:
            self.set_pwm(num, 4096, 0)
        elif val == 0:
            self.set_pwm(num, 0, 4096)
        else:
            self.set_pwm(num, 0, val)

    def set_oscillator_frequency(self, freq: int) -> None:
        """The oscillator frequency the prescale formula assumes."""
        self._oscillator_freq = freq

    def get_oscillator_frequency(self) -> int:
        """The assumed oscillator frequency."""
        return self._oscillator_freq

    def read8(self, addr: int) -> int:
        """Repeated-start register read; returns `addr` itself when the read fails."""
        buffer = bytearray([addr])
        assert self.i2c_dev is not None
        self.i2c_dev.write_then_read(bytes(buffer), buffer, 1)
        return buffer[0]

    def write8(self, addr: int, d: int) -> None:
        """[reg, value] with STOP (result not reported)."""
        assert self.i2c_dev is not None
        self.i2c_dev.write(bytes([addr, d & 0xFF]))


"""Hardware seen from the chip side, register level, as the firmware's drivers drive it.

* `i2c_bus`  - the I2C bus: 7-bit addresses, bus time from the SCL clock plus a per-transaction
  driver overhead, faults, conflict checks, `k.i2c_event(...)` per transaction;
* `faults`   - address/data NACK, timeout, SDA stuck (cleared by bit-banged clocks), corrupted
  reads, power loss; triggered at a time, on the n-th transaction or with a seeded chance;
* `regs`     - register maps declared as data;
* `bmi270`   - Bosch BMI270 IMU (0x68);
* `vl53l5cx` - ST VL53L5CX 8x8 ToF (0x29);
* `pca9685`  - NXP PCA9685 PWM controller (0x40 / All-Call 0x70);
* `tb6612`   - the TB6612 H-bridges fed by PCA9685 channels -> signed motor duties for the world.

Chips take an optional `clock` callable and, for sensing, a `world` (docs/CONTRACT.md); the bus
binds them to a kernel with `bus.attach(k)` (do it before the firmware runs, so that the SDA
line and SCL clock count are on `k.pins` for the start-up bus recovery).
"""

"""Ported driver stacks (BMI270, VL53L5CX, PCA9685) on emu.arduino's Wire, delay and millis."""

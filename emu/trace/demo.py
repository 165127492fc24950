"""A small robot-like program for the tracing docs and benchmark: ``emu.trace.demo:app_main``.

- "imu" (prio 6, core 1): every 2 ms arms a data-ready interrupt, waits for it (the ISR gives a
  binary semaphore), reads 12 bytes over I2C under the bus mutex, filters (60 µs) and queues
  the sample.
- "control" (prio 5, core 1): per sample, 300 µs of control math in a "control step" range and
  four motor-duty signals.
- "tof" (prio 4, core 0): every 15 ms a 128-byte ranging read (3 ms) over I2C under the same
  mutex, so the imu sometimes waits for the bus and misses its period.
- "telemetry" (prio 2, core 0): every 50 ms copies shared state in a critical section and
  prints a Serial line.
"""

from __future__ import annotations

import math

from emu.arduino import Serial
from emu.freertos import (
    cpu_us,
    pdMS_TO_TICKS,
    portENTER_CRITICAL,
    portEXIT_CRITICAL,
    portMAX_DELAY,
    portMUX_TYPE,
    vQueueAddToRegistry,
    vTaskDelete,
    xQueueCreate,
    xQueueReceive,
    xQueueSend,
    xSemaphoreCreateBinary,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreGiveFromISR,
    xSemaphoreTake,
    xTaskCreatePinnedToCore,
    xTaskDelayUntil,
    xTaskGetTickCount,
)
from emu.kernel import current_kernel
from emu.trace import markers

I2C_BYTE_NS = 22_500  # 400 kHz: 9 bit times per byte
I2C_OVERHEAD_NS = 100_000


def _i2c(addr: int, rw: str, nbytes: int) -> None:
    """One I2C transaction on "i2c0": the event a bus model reports, and the wait."""
    k = current_kernel()
    dur = I2C_OVERHEAD_NS + (nbytes + 1) * I2C_BYTE_NS
    k.i2c_event("i2c0", addr, rw, nbytes, k.now_ns, dur, "ok")
    k.block_ns(dur, "i2c", "i2c0")


def app_main() -> None:
    """Create the demo's tasks."""
    bus = xSemaphoreCreateMutex()
    vQueueAddToRegistry(bus, "wire")
    drdy = xSemaphoreCreateBinary()
    vQueueAddToRegistry(drdy, "imu_drdy")
    samples = xQueueCreate(4, 0)
    vQueueAddToRegistry(samples, "samples")
    state_mux = portMUX_TYPE("state_mux")
    state = {"pose": 0.0, "n": 0}

    def isr() -> None:
        xSemaphoreGiveFromISR(drdy, None)

    def imu(_: object) -> None:
        last = [xTaskGetTickCount()]
        n = 0
        while True:
            k = current_kernel()
            k.raise_interrupt(1, isr, at_ns=k.now_ns + 150_000, name="imu_drdy")
            xSemaphoreTake(drdy, portMAX_DELAY)
            xSemaphoreTake(bus, portMAX_DELAY)
            _i2c(0x6A, "r", 12)
            xSemaphoreGive(bus)
            cpu_us(60)  # unpack and filter the sample
            n += 1
            xQueueSend(samples, n, 0)
            xTaskDelayUntil(last, pdMS_TO_TICKS(2))

    def control(_: object) -> None:
        box = [0]
        while True:
            xQueueReceive(samples, box, portMAX_DELAY)
            with markers.span("control step"):
                phase = box[0] * 0.01
                duties = [math.sin(phase + i) * 0.5 for i in range(4)]
                cpu_us(300)
            for name, d in zip(("fl", "fr", "bl", "br"), duties, strict=True):
                markers.signal(f"motor_{name}", round(d, 3))
            portENTER_CRITICAL(state_mux)
            state["pose"] += duties[0] * 0.001
            state["n"] += 1
            portEXIT_CRITICAL(state_mux)

    def tof(_: object) -> None:
        last = [xTaskGetTickCount()]
        while True:
            xSemaphoreTake(bus, portMAX_DELAY)
            _i2c(0x29, "r", 128)
            xSemaphoreGive(bus)
            cpu_us(500)
            xTaskDelayUntil(last, pdMS_TO_TICKS(15))

    def telemetry(_: object) -> None:
        last = [xTaskGetTickCount()]
        while True:
            portENTER_CRITICAL(state_mux)
            cpu_us(20)
            snap = dict(state)
            portEXIT_CRITICAL(state_mux)
            markers.counter("control steps", snap["n"])
            Serial.println(f"n={snap['n']} pose={snap['pose']:.4f}")
            xTaskDelayUntil(last, pdMS_TO_TICKS(50))

    xTaskCreatePinnedToCore(imu, "imu", 4096, None, 6, None, 1)
    xTaskCreatePinnedToCore(control, "control", 4096, None, 5, None, 1)
    xTaskCreatePinnedToCore(tof, "tof", 4096, None, 4, None, 0)
    xTaskCreatePinnedToCore(telemetry, "telemetry", 4096, None, 2, None, 0)
    vTaskDelete(None)

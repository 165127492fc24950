"""Determinism and replay of choice answers; the Arduino layer; esp_restart."""

from emu import Kernel
from emu.arduino import (
    HIGH,
    INPUT_PULLUP,
    LOW,
    OUTPUT,
    Serial,
    arduino_main,
    delay,
    delayMicroseconds,
    digitalRead,
    digitalWrite,
    feed_serial,
    micros,
    millis,
    pinMode,
)
from emu.choice import Strategy
from emu.freertos import (
    cpu_us,
    esp_restart,
    pcTaskGetName,
    pdMS_TO_TICKS,
    portMAX_DELAY,
    uxTaskPriorityGet,
    vTaskDelay,
    vTaskDelete,
    xPortGetCoreID,
    xSemaphoreCreateMutex,
    xSemaphoreGive,
    xSemaphoreTake,
    xTaskCreatePinnedToCore,
    xTaskGetTickCount,
)
from emu.kernel import current_kernel


def contended():
    m = xSemaphoreCreateMutex()

    def worker(name, core):
        def body(_):
            for _ in range(20):
                xSemaphoreTake(m, portMAX_DELAY)
                cpu_us(70)
                xSemaphoreGive(m)
                cpu_us(30)
            Serial.println(f"{name} done at {micros()}")
            vTaskDelete(None)
        return body
    xTaskCreatePinnedToCore(worker("a", 0), "a", 2048, None, 3, None, 0)
    xTaskCreatePinnedToCore(worker("b", 1), "b", 2048, None, 3, None, 1)
    vTaskDelete(None)


class Plan(Strategy):
    """Answers from a dict {index: answer}."""

    max_delay_us = 50

    def __init__(self, plan):
        self.plan = plan

    def choose(self, kind, n, task, index):
        return min(self.plan.get(index, 0), n - 1)


def test_same_program_same_answers_same_hash():
    hashes = {Kernel(seed=1).run(contended, until_ms=50).event_hash() for _ in range(3)}
    assert len(hashes) == 1
    plans = {Kernel(strategy=Plan({5: 20})).run(contended, until_ms=50).event_hash()
             for _ in range(3)}
    assert len(plans) == 1


def test_changing_one_answer_changes_the_hash():
    base = Kernel(strategy=Plan({})).run(contended, until_ms=50)
    other = Kernel(strategy=Plan({7: 33})).run(contended, until_ms=50)
    assert base.event_hash() != other.event_hash()
    assert other.choice_log and other.choice_log[0][0] == 7
    assert base.log != other.log


def test_replaying_the_choice_log_reproduces_the_run():
    k1 = Kernel(strategy=Plan({3: 10, 11: 40, 30: 5})).run(contended, until_ms=50)
    replay = {i: a for i, _, a in k1.choice_log}
    k2 = Kernel(strategy=Plan(replay)).run(contended, until_ms=50)
    assert k1.event_hash() == k2.event_hash() and k1.log == k2.log


def test_arduino_time_delay_busy_wait_and_loop_task():
    seen = {}

    def setup():
        Serial.begin(115200)
        seen["task"] = (pcTaskGetName(None), xPortGetCoreID(), uxTaskPriorityGet(None))
        seen["t0"] = (millis(), micros())
        delayMicroseconds(250)  # a busy-wait: no tick, exact
        seen["t1"] = micros()
        delay(3)
        seen["t2"] = (millis(), xTaskGetTickCount())

    count = [0]

    def loop():
        count[0] += 1
        delay(2)

    k = Kernel()
    k.run(arduino_main(setup, loop), until_ms=21)
    assert seen["task"] == ("loopTask", 1, 1)
    assert seen["t0"] == (0, 0) and seen["t1"] == 250
    assert seen["t2"] == (3, 3)  # delay(3) from 0.25 ms wakes on the tick at 3 ms
    assert count[0] == 10  # loops at 3, 5, ..., 21 (events at until_ms itself still run)


def test_serial_lines_timestamps_and_input():
    def app_main():
        Serial.print("a")
        Serial.print("b\nc")
        vTaskDelay(5)
        Serial.println("")
        Serial.printf("%d-%s\n", 7, "x")
        got = []
        while Serial.available():
            got.append(chr(Serial.read()))
        Serial.println("".join(got))
        vTaskDelete(None)

    k = Kernel()
    feed_serial(k, "hi\n", at_ms=2)
    k.run(app_main, until_ms=10)
    assert k.log == ["ab", "c", "7-x", "hi", ""]
    assert k.log_times == [0, 5_000_000, 5_000_000, 5_000_000, 5_000_000]


def test_pins_driven_by_devices_and_open_drain():
    out = []

    def app_main():
        k = current_kernel()
        pinMode(5, INPUT_PULLUP)
        out.append(digitalRead(5))
        k.pins.set_driver(5, lambda: 0)  # a device holds the line low
        out.append(digitalRead(5))
        pinMode(6, OUTPUT)
        digitalWrite(6, HIGH)
        digitalWrite(6, LOW)
        out.append(k.pins.history[6])
        vTaskDelete(None)

    Kernel().run(app_main, until_ms=1)
    assert out == [1, 0, [(0, 1), (0, 0)]]


def test_esp_restart_restarts_the_app_and_keeps_devices():
    boots = []

    def app_main():
        k = current_kernel()
        cpu_us(300)
        boots.append((k.boot_count, k.now_ns, k.hw["dev"]["value"], millis(), micros(),
                      xTaskGetTickCount()))
        k.hw["dev"]["value"] += 1
        if k.boot_count < 2:
            vTaskDelay(pdMS_TO_TICKS(10))
            esp_restart()
        vTaskDelete(None)

    k = Kernel()
    k.hw["dev"] = {"value": 0}
    k.run(app_main, until_ms=100)
    # the chip's clocks start again at each boot; the devices keep their state
    assert boots == [(0, 300_000, 0, 0, 300, 0), (1, 10_300_000, 1, 0, 300, 0),
                     (2, 20_300_000, 2, 0, 300, 0)]
    assert "rst:0xc (RTC_SW_CPU_RST),boot:0x8 (SPI_FAST_FLASH_BOOT)" in k.log
    # with a boot time, the app starts 0.25 ms after the restart; ticks count from the restart
    boots.clear()
    k = Kernel(boot_time_ms=0.25)
    k.hw["dev"] = {"value": 0}
    k.run(app_main, until_ms=100)
    assert boots == [(0, 300_000, 0, 0, 300, 0), (1, 10_550_000, 1, 0, 550, 0),
                     (2, 20_550_000, 2, 0, 550, 0)]


def test_pause_and_continue_a_run():
    ticks = []

    def app_main():
        while True:
            ticks.append(xTaskGetTickCount())
            vTaskDelay(10)

    k = Kernel()
    k.run(app_main, until_ms=25)
    assert ticks == [0, 10, 20]
    k.run(until_ms=45)
    assert ticks == [0, 10, 20, 30, 40]
    k.close()

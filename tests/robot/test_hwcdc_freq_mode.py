"""Scenario keys of issue 14: the Serial (HWCDC) TX-buffer cost and the VL53L5CX freq_mode."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from emu import Kernel
from emu.arduino import Serial, feed_serial, millis
from emu.freertos import vTaskDelay, vTaskDelete, xTaskCreatePinnedToCore
from emu.hooks import Monitor
from emu.hwcdc import HWCDC, TX_BUFFER_BYTES
from robot.assembly import build_robot
from world.scenario import ScenarioError, SerialSpec, ToFSpec, default_scenario, parse_scenario


class Ranges(Monitor):
    """Marker ranges opened and closed, per task."""

    def __init__(self) -> None:
        self.ranges: list[tuple[int, str, str, str]] = []

    def range(self, t_ns: int, actor: Any, name: str, begin: bool) -> None:
        self.ranges.append((t_ns, actor.name if actor else "-", name, "B" if begin else "E"))

    def event(self, t_ns: int, actor: Any, kind: str, fields: dict[str, Any]) -> None:
        if kind == "range":
            self.range(t_ns, actor, fields["name"], fields["phase"] == "begin")


def _printer(cdc: HWCDC | None, lines: list[str], *, until_ms: int = 1000,
             monitors: tuple = ()) -> tuple[Kernel, list[int]]:
    """One task prints ``lines`` at 10 ms; returns the kernel and when each print returned."""
    k = Kernel(seed=0, monitors=list(monitors))
    if cdc is not None:
        k.hw["hwcdc"] = cdc
    done: list[int] = []

    def body(_: Any) -> None:
        vTaskDelay(10)
        for line in lines:
            Serial.println(line)
            done.append(millis())
        vTaskDelete(None)

    def app() -> None:
        xTaskCreatePinnedToCore(body, "printer", 4096, None, 1, None, 1)
    k.run(app, until_ms=until_ms)
    return k, done


STORM = ["x" * 98] * 20  # 20 lines of 98 + CR LF = 2000 bytes


def test_without_a_port_model_serial_takes_no_time() -> None:
    _, done = _printer(None, STORM)
    assert done == [10] * 20


def test_no_host_attached_prints_never_wait_and_keep_the_newest_bytes() -> None:
    cdc = HWCDC(host_attached=False)
    _, done = _printer(cdc, STORM)
    assert done == [10] * 20
    assert cdc.level == TX_BUFFER_BYTES and cdc.stats.bytes_dropped == 2000 - TX_BUFFER_BYTES
    assert cdc.stats.waits == 0


def test_attached_host_drains_at_its_rate_and_the_print_storm_waits() -> None:
    cdc = HWCDC(host_attached=True, drain_bytes_per_s=10_000)  # 10 bytes per ms
    mon = Ranges()
    k, done = _printer(cdc, STORM, monitors=(mon,))
    # 256 bytes fit at once, the other 1744 drain at 10 B/ms, polled once per tick
    assert done[-1] == pytest.approx(10 + (2000 - 256) / 10, abs=2)
    assert cdc.stats.bytes_dropped == 0 and cdc.stats.bytes_written == 2000
    assert cdc.stats.waits >= 15 and all(task == "printer" for _, _, task in
                                         cdc.stats.wait_spans)
    assert [r for r in mon.ranges if r[2] == "HWCDC TX full"]  # the wait shows in the trace
    assert k.log == STORM  # the Serial log itself is unchanged


def test_a_host_that_stops_reading_times_the_write_out_after_100_ms() -> None:
    cdc = HWCDC(host_attached=True, drain_bytes_per_s=1)  # far below a byte per poll
    _, done = _printer(cdc, ["y" * 1000, "after"])
    assert done[0] == pytest.approx(10 + 100, abs=2)  # 100 polls of 1 ms without progress
    assert cdc.connected is False and cdc.stats.bytes_dropped > 0
    assert done[1] == done[0]  # "disconnected": the next print does not wait


def test_two_printers_serialise_on_tx_lock_and_a_late_one_loses_its_line() -> None:
    cdc = HWCDC(host_attached=True, drain_bytes_per_s=5_000)  # 5 B/ms: 2000 B take ~350 ms
    k = Kernel(seed=0)
    k.hw["hwcdc"] = cdc
    out: dict[str, int] = {}

    def long(_: Any) -> None:
        vTaskDelay(10)
        Serial.print("z" * 2000)
        out["long"] = millis()
        vTaskDelete(None)

    def short(_: Any) -> None:
        vTaskDelay(20)
        out["short_rc"] = Serial.print("short\n")
        out["short"] = millis()
        vTaskDelete(None)

    def app() -> None:
        xTaskCreatePinnedToCore(long, "long", 4096, None, 1, None, 1)
        xTaskCreatePinnedToCore(short, "short", 4096, None, 2, None, 0)
    k.run(app, until_ms=1000)
    assert out["short"] == pytest.approx(20 + 100, abs=2)  # tx_lock wait of 100 ms, then lost
    assert cdc.stats.lock_timeouts == 1
    assert out["long"] == pytest.approx(10 + (2000 - 256) / 5, abs=3)


def test_serial_scenario_keys_are_validated() -> None:
    s = parse_scenario("[serial]\nhost_attached = true\ndrain_bytes_per_s = 1000.0\n")
    assert s.serial == SerialSpec(True, 1000.0, 256)
    with pytest.raises(ScenarioError, match="serial.drain_bytes_per_s"):
        parse_scenario("[serial]\ndrain_bytes_per_s = 0.0\n")
    with pytest.raises(ScenarioError, match="serial.colour"):
        parse_scenario("[serial]\ncolour = 1\n")


def test_robot_help_storm_blocks_looptask_with_a_slow_host() -> None:
    sc = dataclasses.replace(default_scenario(), timeline=(),
                             serial=SerialSpec(host_attached=True, drain_bytes_per_s=2000.0))
    robot = build_robot(sc)
    try:
        feed_serial(robot.kernel, "help\n", at_ms=2500)
        robot.run(until_ms=4000)
        cdc = robot.kernel.hw["hwcdc"]
        log = robot.kernel.log
    finally:
        robot.close()
    assert "[BugBot] usb init: 1" in log  # the attached host powers USB
    spans = [(a, b) for a, b, task in cdc.stats.wait_spans if task == "loopTask"]
    assert spans and spans[0][0] < 1000e6  # the boot log itself already fills the buffer
    loop = [(a, b) for a, b in spans if a >= 2500e6]
    waited = sum(b - a for a, b in loop) / 1e6
    help_bytes = sum(len(x) + 2 for x in log[log.index("[CFG] Commands:"):][:23])
    assert waited == pytest.approx((help_bytes - 256) / 2.0, rel=0.1)  # ~0.6 s at 2 kB/s


# ---------------------------------------------------------------------- VL53L5CX freq_mode


@pytest.mark.parametrize("mode", ["reject", "lenient"])
def test_vl53l5cx_freq_mode_from_the_scenario(mode: str) -> None:
    sc = dataclasses.replace(default_scenario(), timeline=(), tof=ToFSpec(freq_mode=mode))
    robot = build_robot(sc)
    try:
        robot.run(until_ms=6000)
        tof = robot.vl53l5cx
        log = robot.kernel.log
        frames = list(robot.app.firmware.lidar.stats.frame_ns)
    finally:
        robot.close()
    assert tof.freq_mode == mode
    rejected = "[LidarLib] setRangingFrequency(30) rejected by sensor" in log
    if mode == "reject":  # the default: the firmware's boot log line 36
        assert rejected and tof.frequency_hz == 15
    else:  # the rate is stored (the ULD reads 30 back), ranging stays at the 8x8 maximum
        assert not rejected and tof.frequency_hz == 30
    late = [t / 1e6 for t in frames if t > 4.5e9]
    rate = (len(late) - 1) / ((late[-1] - late[0]) / 1000)
    assert rate == pytest.approx(15.0, abs=0.5)


def test_freq_mode_is_validated() -> None:
    with pytest.raises(ScenarioError, match="tof.freq_mode"):
        parse_scenario('[tof]\nfreq_mode = "fast"\n')
    assert default_scenario().tof.freq_mode == "reject"


def test_run_summary_reports_serial_waits_and_flash_stalls(tmp_path, capsys) -> None:
    from robot.cli import main
    sc = tmp_path / "host.toml"
    sc.write_text('name = "serial-host"\nduration_ms = 3000\n[serial]\nhost_attached = true\n'
                  'drain_bytes_per_s = 4000.0\n')
    assert main(["run", "--quiet", "--scenario", str(sc)]) == 0
    out = capsys.readouterr().out
    serial = next(ln for ln in out.splitlines() if ln.startswith("Serial (USB-CDC"))
    assert "host at 4000 B/s" in serial and "(loopTask)" in serial and "0 bytes lost" in serial
    assert "Flash: 1 sector erases, 2 page programs; both cores stalled 46.4 ms" in out

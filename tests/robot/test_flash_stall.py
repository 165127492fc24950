"""Flash writes stall both cores (H22c, emu/flash.py): a LittleFS save holds every task off."""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import pytest

from emu import Kernel
from emu.arduino import feed_serial, millis
from emu.flash import FLASH_TIMES, flash_stats
from emu.freertos import vTaskDelay, vTaskDelete, xTaskCreatePinnedToCore
from robot.assembly import build_robot
from services.config.littlefs import LittleFS
from services.fixes import FirmwareFixes
from world.scenario import default_scenario

ERASE_MS = FLASH_TIMES["sector_erase_us"] / 1000
PROGRAM_MS = FLASH_TIMES["page_program_us"] / 1000


def test_a_file_write_stalls_both_cores_not_just_the_writer(tmp_path: Path) -> None:
    fs = LittleFS(tmp_path)
    ticks: dict[int, list[int]] = {0: [], 1: []}
    out: dict[str, Any] = {}

    def ticker(core: int) -> Any:
        def body(_: Any) -> None:
            while True:
                ticks[core].append(millis())
                vTaskDelay(1)
        return body

    def writer(_: Any) -> None:
        vTaskDelay(10)
        assert fs.begin()
        out["t0"] = millis()
        with fs.open("/x.cfg", "w") as f:  # type: ignore[union-attr]
            f.write(b"k=v\n" * 75)  # 300 bytes: 1 erase, 2 pages, 1 metadata page
        out["t1"] = millis()
        out["stats"] = flash_stats()
        vTaskDelete(None)

    def app() -> None:
        for core in (0, 1):  # priority 5: above the writer, below the IPC tasks
            xTaskCreatePinnedToCore(ticker(core), f"t{core}", 2048, None, 5, None, core)
        xTaskCreatePinnedToCore(writer, "writer", 4096, None, 1, None, 1)
    k = Kernel(seed=0)
    k.run(app, until_ms=100)
    st = out["stats"]
    assert (st.erases, st.programs) == (1, 3)
    assert out["t1"] - out["t0"] == pytest.approx(ERASE_MS + 3 * PROGRAM_MS, abs=1)
    for core in (0, 1):  # neither core ran its higher-priority task during the erase
        gaps = [b - a for a, b in zip(ticks[core], ticks[core][1:], strict=False)]
        assert max(gaps) == pytest.approx(ERASE_MS, abs=1)
    assert {t.name for t in k.tasks} >= {"ipc0", "ipc1"}
    assert (tmp_path / "x.cfg").read_bytes() == b"k=v\n" * 75


def test_no_kernel_no_stall(tmp_path: Path) -> None:
    fs = LittleFS(tmp_path)
    assert fs.begin()
    with fs.open("/y.cfg", "w") as f:  # type: ignore[union-attr]
        assert f.write(b"a=1\n") == 4
    assert flash_stats() is None


def test_serial_save_stalls_odom_and_motion_on_the_robot() -> None:
    sc = dataclasses.replace(default_scenario(), timeline=())
    robot = build_robot(sc, fixes=FirmwareFixes(h2=True))  # h2: odom runs its 5 ms loop by 3 s
    try:
        feed_serial(robot.kernel, "save\n", at_ms=3500)
        robot.run(until_ms=4000)
        fw = robot.app.firmware
        stalls = robot.kernel.locals["flash_op"].stats.stalls
        publish = [t / 1e6 for t in fw.odom.stats.publish_ns if 3400e6 < t < 3900e6]
        log = robot.kernel.log
    finally:
        robot.close()
    erases = [(a / 1e6, b / 1e6) for a, b, op in stalls if op == "erase" and a > 3400e6]
    assert len(erases) == 4  # saveAll: wifi, motion, system, arena
    assert "[CFG] Saved OK" in log
    gaps = [(a, b - a) for a, b in zip(publish, publish[1:], strict=False)]
    long_gaps = [g for a, g in gaps if g > 20]
    assert len(long_gaps) >= 4 and all(g >= ERASE_MS - 1 for g in long_gaps)  # one per erase
    assert any(e0 - 5 <= a <= e0 for a, _ in gaps for e0, _ in erases)  # the gaps are the stalls

"""DiagService is the firmware's serial shell: no task of its own, commands handled in loopTask on
loop()'s next pass, with the lines serial-log.md lists."""

from __future__ import annotations

import dataclasses
from typing import Any

from emu.arduino import feed_serial
from emu.hooks import Monitor
from robot.assembly import build_robot
from services.diag_service import DiagService
from world.scenario import default_scenario

FEED_MS = 2500.0


class Printers(Monitor):
    """Which task printed each Serial line (the kernel's serial events)."""

    def __init__(self) -> None:
        self.by_line: list[tuple[str, str]] = []

    def event(self, t_ns: int, actor: Any, kind: str, fields: dict[str, Any]) -> None:
        if kind == "serial":
            self.by_line.append((str(fields["line"]),
                                 getattr(actor, "name", "")))


def test_shell_commands_run_in_loop_task_with_the_firmware_lines() -> None:
    mon = Printers()
    sc = dataclasses.replace(default_scenario(), timeline=(), duration_ms=2700.0)
    robot = build_robot(sc, profile="shipped", monitors=[mon])
    try:
        feed_serial(robot.kernel, "temp\r\n  \nbogus\nlist\n", at_ms=FEED_MS)
        robot.run(until_ms=2700.0)
        k = robot.kernel
        fw = robot.app.firmware
        assert isinstance(fw.diag, DiagService) and fw.diag.lines == 3  # the blank line: none
        after = [line for t, line in zip(k.log_times, k.log, strict=True) if t >= FEED_MS * 1e6]
        assert after[0] == "[TEMP] ESP32-S3 die: 42.0 C"
        assert after[1] == "[CFG] Unknown command: bogus  (type 'help')"
        assert "[CFG] sta_ssid=" in after and "[CFG] espnow_channel=1" in after
        assert not {t.name for t in k.tasks} & {"diag", "DiagService"}  # no task of its own
        printers = {name for line, name in mon.by_line if line.startswith("[TEMP]")}
        assert printers == {"loopTask"}
    finally:
        robot.close()

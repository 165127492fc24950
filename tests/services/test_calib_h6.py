"""H6's race (firmware-locking.md): a cancel in async_tcp preempts CalibService::tick after its
phase read; the resumed tick acts on the stale phase, so the robot drives on after the cancel.

The rig is the firmware's: loopTask (core 1, priority 1) ticks every 2 ms while the simulated
robot moves and sees its tag; async_tcp (core 1, priority 10) wakes every 1 ms, and 2 us after
the tick boundary (half-way into the tick's CPU time, after its phase read) cancels the
calibration once it is in its forward move. Fix h6 serialises trigger, cancel and tick.
"""

from __future__ import annotations

from typing import Any

import pytest

from emu import Kernel
from emu.freertos import vTaskDelay, vTaskDelete, xTaskCreatePinnedToCore
from emu.kernel import current_kernel
from services.calib_service import FWD_MOVE, IDLE, CalibService
from services.costs import COSTS
from services.fixes import FAITHFUL, FirmwareFixes
from tests.services.test_calib_service import WS, Sim

PREEMPT_NS = round(COSTS["calib.tick"].us * 500)  # half-way into the tick's CPU time


def _race(fixes: FirmwareFixes) -> dict[str, Any]:
    sim, ws = Sim(), WS()
    cal = CalibService(fixes)
    box: dict[str, Any] = {"in_tick": False, "cancel_ns": None, "after": []}

    def loop_task(_: Any) -> None:
        cal.begin(sim, sim, ws, None)
        cal.trigger()
        i = 0
        while True:
            vTaskDelay(2)
            sim.step(0.002)
            if i % 33 == 0:
                cal.on_april_tags(1, [sim.tag()])
            i += 1
            box["in_tick"] = True  # test instrumentation: where loopTask is
            cal.tick()
            box["in_tick"] = False
            if box["cancel_ns"] is not None:
                box["after"].append(sim.cmd)

    def async_tcp(_: Any) -> None:
        k = current_kernel()
        while box["cancel_ns"] is None:
            vTaskDelay(1)
            k.block_ns(PREEMPT_NS, "io", None)  # the frame arrives mid-tick
            if box["in_tick"] and cal.phase_ == FWD_MOVE:
                box["cancel_ns"] = k.now_ns
                box["phase_seen"] = cal.phase_
                cal.cancel()
        vTaskDelete(None)

    def app() -> None:
        xTaskCreatePinnedToCore(loop_task, "loopTask", 8192, None, 1, None, 1)
        xTaskCreatePinnedToCore(async_tcp, "async_tcp", 8192, None, 10, None, 1)
        vTaskDelete(None)

    k = Kernel(seed=0)
    k.run(app, until_ms=4000)
    assert not [f for f in k.findings if f.severity == "error"], k.findings
    box.update(sim=sim, cal=cal, ws=ws)
    return box


def test_faithful_cancel_inside_a_tick_is_overridden_by_the_stale_phase() -> None:
    box = _race(FAITHFUL)
    assert box["cancel_ns"] is not None and box["phase_seen"] == FWD_MOVE
    cal, sim = box["cal"], box["sim"]
    assert cal.phase_ == IDLE and '{"calib_status":"idle"}' in box["ws"].texts
    # the cancel stopped the motors, then the preempted tick drove forward again ...
    i = sim.cmds.index((0.0, 0.0, 0.0), len(sim.cmds) - len(box["after"]) - 2)
    assert sim.cmds[i + 1][0] == pytest.approx(0.35, abs=0.05)
    # ... and nothing stops it: every later tick sees IDLE and leaves the command alone
    assert len(box["after"]) > 100 and all(c == sim.cmds[i + 1] for c in box["after"])


def test_fix_h6_cancel_waits_for_the_tick_and_the_robot_stays_stopped() -> None:
    box = _race(FirmwareFixes(h6=True))
    assert box["cancel_ns"] is not None and box["phase_seen"] == FWD_MOVE
    cal, sim = box["cal"], box["sim"]
    assert cal.phase_ == IDLE
    assert sim.cmds[-1] == (0.0, 0.0, 0.0)
    assert len(box["after"]) > 100 and all(c == (0.0, 0.0, 0.0) for c in box["after"])

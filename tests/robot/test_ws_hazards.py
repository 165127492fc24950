"""H8 and H15 on the robot: the race detectors report WebWS's client list and cleanup timer (H8)
and its callbacks (H15) in the faithful build, and nothing on WebWS with the fixes h8 and h15."""

from __future__ import annotations

import pytest

from emu.detectors import default_detectors
from robot.assembly import build_robot
from services.fixes import FirmwareFixes

UNTIL_MS = 5100  # past the first 5 s cleanup of WebWS::poll (loopTask and net_tx)


def webws_findings(**fixes: bool) -> tuple[list[str], object]:
    r = build_robot(fixes=FirmwareFixes(h2=True, **fixes),
                    monitors=[default_detectors(stop="never")])
    try:
        r.run(until_ms=UNTIL_MS)
        ms = [f.message for f in r.kernel.findings
              if f.kind in ("race", "lockset") and "'WebWS." in f.message]
        return ms, r.app.firmware.ws.stats
    finally:
        r.close()


@pytest.fixture(scope="module")
def faithful():
    return webws_findings()


def _on(ms: list[str], what: str) -> bool:
    return any(f"'{what}" in m for m in ms)


def test_faithful_build_reports_h8_and_h15(faithful):
    ms, _ = faithful
    assert _on(ms, "WebWS.ws_._clients'")  # H8: async_tcp appends, net_tx/loopTask iterate
    assert _on(ms, "WebWS.poll.lastCleanupMs'")  # H8: the static timer of loopTask and net_tx
    assert _on(ms, "WebWS.onConnect_'")  # H15: assigned by loopTask after begin()
    assert all(any(f"'WebWS.{x}" in m for x in ("ws_.", "poll.", "on")) for m in ms), ms


def test_fix_h8_locks_the_client_list(faithful):
    ms, st = webws_findings(h8=True)
    assert not _on(ms, "WebWS.ws_.") and not _on(ms, "WebWS.poll.")
    assert _on(ms, "WebWS.on")  # H15 is another hazard
    assert st.cleanups >= 2 and st.sent_binary > 0  # still cleaned up and sending


def test_fix_h15_locks_the_callbacks(faithful):
    ms, st = webws_findings(h15=True)
    assert not _on(ms, "WebWS.on")
    assert _on(ms, "WebWS.ws_.")
    assert st.rx_text + st.rx_vector > 0  # the callbacks still run

"""The platform on the robot: the default run has ESP-IDF's system tasks busy with its traffic,
neither watchdog fires (and arming them changes nothing), and the ground sensor stays off."""

from __future__ import annotations

from emu.esp_system_tasks import BEACON_INTERVAL_NS, COSTS
from robot.assembly import build_robot


def test_the_default_run_trips_no_watchdog_and_feeds_the_system_tasks() -> None:
    robot = build_robot()
    try:
        robot.run()
        k = robot.kernel
        w = k.hw["watchdogs"]
        assert w.stats.panics == [] and k.boot_count == 0
        assert not [f for f in k.findings if f.kind.endswith("wdt_panic")]
        assert w.stats.checks >= robot.scenario.duration_ms // 100 - 1
        st = k.sys["esp_system_tasks"]
        wifi, tcpip = st.wifi.stats, st.tcpip.stats
        sent = len(robot.net.outbox)
        assert sent > 50
        # every frame the robot sent went through tcpip and wifi; the host's commands came in
        assert tcpip.items["tx_segment"] >= sent and wifi.items["tx_frame"] >= sent
        assert tcpip.items["rx_segment"] >= len(robot.scenario.timeline)
        assert st.beacons >= (robot.scenario.duration_ms - 3000) * 1_000_000 // BEACON_INTERVAL_NS
        assert wifi.cpu_ns >= st.beacons * COSTS["wifi_beacon"].ns()
        names = {t.name: t for t in k.tasks}
        assert (names["wifi"].prio, names["tcpip"].prio) == (23, 18)
    finally:
        robot.close()


def test_arming_the_watchdogs_and_wiring_the_ground_sensor_change_nothing() -> None:
    hashes = []
    for kw in ({}, {"watchdogs": False}, {"ground_sensors": True}):
        robot = build_robot(**kw)
        try:
            robot.run(6000)
            hashes.append(robot.event_hash())
            assert ("spi2" in robot.kernel.hw) == bool(kw.get("ground_sensors"))
        finally:
            robot.close()
    assert hashes[0] == hashes[1] == hashes[2]

"""SDCardDriver: the seed profiles mount the optional card at boot when log_to_sd=1; an empty
slot (the default) prints the driver's "[SD] Mount failed"; the shipped build never mounts."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from devices.sd_card import CARD_NONE, SdCard
from robot.assembly import build_robot
from tests.config_dirs import shipped_root
from world.scenario import SdCardSpec, default_scenario, parse_scenario

SD_LINES = ("[SD] Mount failed", "[SD] No card attached", "[SD] Mounted OK")


def fs_with(root: Path, log_to_sd: bool) -> Path:
    return shipped_root(root, {"system.cfg": f"log_to_sd={int(log_to_sd)}\n"})


def boot_lines(tmp: Path, profile: str, log_to_sd: bool, card: SdCardSpec,
               slot: SdCard | None = None) -> list[str]:
    sc = dataclasses.replace(default_scenario(), timeline=(), duration_ms=1200.0, sdcard=card)
    robot = build_robot(sc, fs_root=fs_with(tmp, log_to_sd), profile=profile)
    if slot is not None:
        robot.kernel.hw["sdcard"] = slot
    try:
        robot.run(until_ms=1200.0)
        assert not robot.kernel.findings
        return list(robot.kernel.log)
    finally:
        robot.close()


def sd(lines: list[str]) -> list[str]:
    return [line for line in lines if line.startswith(SD_LINES)]


def test_missing_card_is_the_default_and_prints_mount_failed(tmp_path: Path) -> None:
    lines = boot_lines(tmp_path, "seed", True, SdCardSpec())
    assert sd(lines) == ["[SD] Mount failed"]
    # right after the config print, before the boot delay's end
    i = lines.index("[SD] Mount failed")
    assert lines[i - 1].startswith("[CONFIG] system bootDelay=")


def test_inserted_card_mounts_with_its_size(tmp_path: Path) -> None:
    assert sd(boot_lines(tmp_path, "seed", True, SdCardSpec(True, 16384))) == \
        ["[SD] Mounted OK (16384 MB)"]


def test_card_of_type_none_is_not_attached(tmp_path: Path) -> None:
    slot = SdCard(inserted=True, card_type=CARD_NONE)
    assert sd(boot_lines(tmp_path, "seed", True, SdCardSpec(), slot)) == ["[SD] No card attached"]


@pytest.mark.parametrize("profile, log_to_sd", [("seed", False), ("shipped", True)])
def test_no_mount_without_log_to_sd_or_in_the_shipped_build(tmp_path: Path, profile: str,
                                                            log_to_sd: bool) -> None:
    assert sd(boot_lines(tmp_path, profile, log_to_sd, SdCardSpec(True))) == []


def test_scenario_sdcard_table_is_validated() -> None:
    sc = parse_scenario('name = "s"\n[sdcard]\ninserted = true\nsize_mb = 32\n')
    assert sc.sdcard == SdCardSpec(True, 32)
    assert default_scenario().sdcard == SdCardSpec(False, 4096)
    with pytest.raises(ValueError, match="size_mb"):
        parse_scenario('name = "s"\n[sdcard]\nsize_mb = 0\n')

"""Config folders for robot tests: the shipped files with one motion.cfg key changed."""

from __future__ import annotations

import shutil
from pathlib import Path

from robot.assembly import SHIPPED_CONFIG


def motion_key_root(tmp_path: Path, key: str, value: str) -> Path:
    """A filesystem root under ``tmp_path`` whose config/ is the shipped one with motion.cfg's
    ``key`` set to ``value`` (the key must be in the shipped file)."""
    cfg = tmp_path / "config"
    cfg.mkdir()
    for f in sorted(SHIPPED_CONFIG.glob("*.cfg")):
        shutil.copyfile(f, cfg / f.name)
    motion = cfg / "motion.cfg"
    lines = motion.read_text().splitlines()
    assert any(line.startswith(f"{key}=") for line in lines), key
    motion.write_text("\n".join(f"{key}={value}" if line.startswith(f"{key}=") else line
                                for line in lines) + "\n")
    return tmp_path

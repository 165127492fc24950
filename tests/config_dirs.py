"""Config folders for tests: the shipped config files, with lines appended or one key changed."""

from __future__ import annotations

import shutil
from collections.abc import Mapping
from pathlib import Path

from robot.assembly import SHIPPED_CONFIG


def shipped_root(root: Path, append: Mapping[str, str] | None = None) -> Path:
    """``root`` as a filesystem root whose config/ holds the shipped files, each file named in
    ``append`` with that text added at its end."""
    cfg = root / "config"
    cfg.mkdir(parents=True)
    for f in sorted(SHIPPED_CONFIG.glob("*.cfg")):
        shutil.copyfile(f, cfg / f.name)
    for name, text in (append or {}).items():
        with open(cfg / name, "a", encoding="utf-8") as fh:
            fh.write(text)
    return root


def key_root(root: Path, file: str, key: str, value: str) -> Path:
    """``root`` with the shipped config, ``key`` of ``file`` set to ``value`` (the key must be
    in the shipped file)."""
    path = shipped_root(root) / "config" / file
    lines = path.read_text().splitlines()
    assert any(line.startswith(f"{key}=") for line in lines), key
    path.write_text("\n".join(f"{key}={value}" if line.startswith(f"{key}=") else line
                              for line in lines) + "\n")
    return root

"""Emulated LittleFS partition: one host directory per robot, with mount/format/write faults.

Mirrors the Arduino `LittleFS` object the firmware uses (begin with format-on-fail, exists,
mkdir, open for read/write, remove, total/used bytes). Paths are FS-absolute ("/config/wifi.cfg")
and always stay inside the robot's directory. Writes follow the firmware: opening with "w"
truncates at once, so a failed or cut-short write leaves an empty or partial file.
"""

from __future__ import annotations

import posixpath
import shutil
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path

from emu.flash import littlefs_file_write

BLOCK_SIZE = 4096
DEFAULT_TOTAL_BYTES = 1_441_792  # 0x160000: a typical 8 MB-flash "spiffs" partition


class FsFault(Enum):
    """Partition state that decides what `begin` finds."""

    NONE = "none"  # a healthy (or blank-and-formattable) partition
    CORRUPT = "corrupt"  # mount fails once; formatting erases everything and then works
    NO_PARTITION = "no_partition"  # mount and format both fail: FS unavailable


@dataclass
class FsFaults:
    """Injected faults: the partition state and per-path write failures / power cuts."""

    partition: FsFault = FsFault.NONE
    fail_open_write: set[str] = field(default_factory=set)  # open(path, "w") returns None
    cut_write_after: dict[str, int] = field(default_factory=dict)  # keep only N bytes


class FsFile:
    """An open file (Arduino `File`): whole-buffer read, appending write, close."""

    def __init__(self, host_path: Path, mode: str, cut_after: int | None = None) -> None:
        self._path = host_path
        self._mode = mode
        self._cut_after = cut_after
        self._written = 0
        self._fh = open(host_path, mode + "b")  # closed by close()

    def read(self) -> bytes:
        """Read the remaining bytes."""
        return self._fh.read()

    def write(self, data: bytes) -> int:
        """Write bytes; returns how many reached flash (fewer after an injected power cut)."""
        if self._cut_after is not None:
            room = max(0, self._cut_after - self._written)
            data = data[:room]
        n = self._fh.write(data)
        self._written += n
        return n

    def size(self) -> int:
        """Current file size in bytes."""
        self._fh.flush()
        return self._path.stat().st_size

    def close(self) -> None:
        """Close the file (idempotent); a written file is committed to flash, stalling both
        cores for the erase and program times (emu/flash.py, H22c; nothing outside a task)."""
        if not self._fh.closed:
            self._fh.close()
            if self._mode in ("w", "a"):
                littlefs_file_write(self._written)

    def __enter__(self) -> FsFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LittleFS:
    """The `LittleFS` object over a host directory (the robot's flash partition)."""

    def __init__(self, root: str | Path, *, total_bytes: int = DEFAULT_TOTAL_BYTES,
                 faults: FsFaults | None = None) -> None:
        self.root = Path(root)
        self.total = total_bytes
        self.faults = faults or FsFaults()
        self.mounted = False
        self.formatted_on_mount = False
        self.begin_calls = 0

    def begin(self, format_on_fail: bool = True, base_path: str = "/littlefs",
              max_open_files: int = 10, label: str = "spiffs") -> bool:
        """Mount; on failure format (erasing the partition) and mount again if allowed."""
        self.begin_calls += 1
        if self.mounted:
            return True
        if self.faults.partition is FsFault.NO_PARTITION:
            return False
        if self.faults.partition is FsFault.CORRUPT or not self.root.is_dir():
            if not format_on_fail:
                return False
            if not self.format():
                return False
            self.formatted_on_mount = True
        self.mounted = True
        return True

    def format(self) -> bool:
        """Erase the partition (everything under the robot's directory)."""
        if self.faults.partition is FsFault.NO_PARTITION:
            return False
        if self.root.exists():
            shutil.rmtree(self.root)
        self.root.mkdir(parents=True)
        if self.faults.partition is FsFault.CORRUPT:
            self.faults.partition = FsFault.NONE
        return True

    def flash_config_image(self, config_dir: str | Path) -> list[str]:
        """A full flash: replace /config with the *.cfg files of `config_dir` (e.g. fixtures)."""
        target = self.root / "config"
        if target.exists():
            shutil.rmtree(target)
        target.mkdir(parents=True)
        names = sorted(p.name for p in Path(config_dir).glob("*.cfg"))
        for name in names:
            shutil.copyfile(Path(config_dir) / name, target / name)
        return [f"/config/{n}" for n in names]

    def end(self) -> None:
        """Unmount."""
        self.mounted = False

    def host_path(self, path: str) -> Path:
        """Map an FS path to the host file; ".." cannot climb above the FS root."""
        norm = posixpath.normpath("/" + path.lstrip("/"))  # a leading "/.." collapses to "/"
        return self.root / norm.lstrip("/")

    def exists(self, path: str) -> bool:
        """True if a file or directory exists at `path`."""
        return self.mounted and self.host_path(path).exists()

    def mkdir(self, path: str) -> bool:
        """Create a directory (and parents); true if it exists afterwards."""
        if not self.mounted:
            return False
        p = self.host_path(path)
        p.mkdir(parents=True, exist_ok=True)
        return p.is_dir()

    def open(self, path: str, mode: str = "r") -> FsFile | None:
        """Open a file: "r" read, "w" truncate+write, "a" append; None on failure."""
        if not self.mounted or mode not in ("r", "w", "a"):
            return None
        p = self.host_path(path)
        if mode == "r":
            return FsFile(p, "r") if p.is_file() else None
        if path in self.faults.fail_open_write or not p.parent.is_dir():
            return None
        return FsFile(p, mode, self.faults.cut_write_after.get(path))

    def read_bytes(self, path: str) -> bytes | None:
        """Convenience: the whole file, or None if it cannot be opened."""
        f = self.open(path, "r")
        if f is None:
            return None
        with f:
            return f.read()

    def remove(self, path: str) -> bool:
        """Delete a file."""
        p = self.host_path(path) if self.mounted else None
        if p is None or not p.is_file():
            return False
        p.unlink()
        return True

    def total_bytes(self) -> int:
        """Partition size in bytes."""
        return self.total

    def used_bytes(self) -> int:
        """Bytes in use, counted in whole 4 KiB blocks per file (LittleFS allocates blocks)."""
        if not self.mounted:
            return 0
        used = 0
        for p in self.root.rglob("*"):
            if p.is_file():
                used += max(1, -(-p.stat().st_size // BLOCK_SIZE)) * BLOCK_SIZE
        return used

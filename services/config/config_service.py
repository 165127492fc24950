"""ConfigService: runtime config files on LittleFS (ConfigService.cpp), parse and save.

Boot: `begin()` mounts (format on failure), creates `/config` and writes any missing file with
struct defaults; `load(cfg)` parses wifi, motion, system, arena into `cfg` in place. `reload` is
the same parse without defaults or file creation. `log` receives exactly the Serial lines the
firmware prints (serial-log.md, ConfigService.cpp); every line the parser does not apply as
written also gets an emulator-side note in `warnings`, which is never printed on Serial.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from services.config.app_config import (
    DEFAULT_CREATION_ORDER,
    LOADED_SECTIONS,
    SECTIONS,
    AppConfig,
    SectionSpec,
    apply_empty_ssid_rule,
)
from services.config.c_numbers import c_trim
from services.config.config_values import convert, format_value
from services.config.littlefs import LittleFS
from services.util.c_printf import c_format

CONFIG_DIR = "/config"
LOG_PREFIX = "[Config] "
COMMENT_PREFIXES = ("#", ";", "//")
UTF16_BOMS = (b"\xff\xfe", b"\xfe\xff")
UTF8_BOM = "\ufeff"

SERIAL = {
    "mount_failed": "[CONFIG] LittleFS mount failed",
    "unavailable": "[CONFIG] LittleFS unavailable, using defaults",
    "reload_failed": "[CONFIG] LittleFS reload failed, FS unavailable",
    "open_failed": "[CONFIG] Failed to open %s for write\n",
    "short_write": "[CONFIG] Short write on %s\n",
    "no_folder": "[CONFIG] /config folder not found; using defaults",
    "missing": "[CONFIG] Missing file: %s\n",
    "utf16": "[CONFIG] ERROR: %s looks like UTF-16. Save as UTF-8/plain text.\n",
    "loading": "[CONFIG] Loading %s\n",
    "malformed": "[CONFIG] Skipping malformed line in %s: %s\n",
    "unknown": "[CONFIG][%s] Unknown key: %s\n",
    "summary": "[CONFIG] wifi=%d motion=%d system=%d arena=%d\n",
    "saved": "[CONFIG] Saved all config files to LittleFS",
}
"""The firmware's ConfigService lines (printf formats; a format without a newline is a println)."""


def _serial(kind: str, *args: object) -> str:
    """One firmware line as it appears in the Serial log (without its line ending)."""
    return c_format(SERIAL[kind], *args).rstrip("\n")


MESSAGES = {
    "utf16": "{path}: starts with a UTF-16 byte order mark, whole file ignored (save as UTF-8)",
    "malformed": "{path}:{line}: malformed line (no '='), ignored: {text!r}{bom}",
    "empty_key": "{path}:{line}: empty key, ignored: {text!r}",
    "unknown": "{path}:{line}: unknown key {key!r} for section {section}, ignored{bom}",
    "value": "{path}:{line}: {key}={value!r}: {notes}",
    "applied_as": "{path}:{line}: {key}={value!r}: {notes}, applied as {applied}",
    "duplicate": "{path}:{line}: duplicate key {key!r} (also on line {first}); the last one wins",
    "missing": "{path} not found, section {section} keeps its current values",
    "mount_failed": "LittleFS mount failed and could not be formatted: using defaults, not loaded",
    "formatted": "LittleFS mount failed: partition formatted (all files erased)",
    "default_written": "{path} missing, written with defaults",
    "default_failed": "{path} missing, could not be written",
    "save_failed": "saveAll: cannot write {path}; stopped (later files keep their old content)",
}
BOM_NOTE = " (a UTF-8 byte order mark is glued to this line)"


def _msg(kind: str, **kw: object) -> str:
    return LOG_PREFIX + MESSAGES[kind].format(**kw)


@dataclass
class ParseReport:
    """Outcome of parsing one file: whether it counted as parsed, applied keys, warnings."""

    path: str
    parsed: bool
    applied: list[tuple[str, str]] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    serial: list[str] = field(default_factory=list)  # the firmware's lines, in order


def parse_config_bytes(data: bytes, section: SectionSpec, target: object,
                       path: str | None = None) -> ParseReport:
    """Apply one file's `key=value` lines to `target` (a section struct) with firmware rules."""
    path = path or section.path
    report = ParseReport(path, parsed=True)
    if data[:2] in UTF16_BOMS:
        report.parsed = False
        report.warnings.append(_msg("utf16", path=path))
        report.serial.append(_serial("utf16", path))
        return report
    report.serial.append(_serial("loading", path))
    lines = data.split(b"\n")
    if lines and lines[-1] == b"":
        lines.pop()
    first_line: dict[str, int] = {}
    for number, raw in enumerate(lines, 1):
        warning = _parse_line(raw.decode("utf-8", "surrogateescape"), number, section, target,
                              path, first_line, report)
        if warning:
            report.warnings.extend(warning)
    return report


def _parse_line(text: str, number: int, section: SectionSpec, target: object, path: str,
                first_line: dict[str, int], report: ParseReport) -> list[str]:
    line = c_trim(text)
    if not line or line.startswith(COMMENT_PREFIXES):
        return []
    bom = BOM_NOTE if line.startswith(UTF8_BOM) else ""
    eq = line.find("=")
    if eq < 0:
        report.serial.append(_serial("malformed", path, line))
        return [_msg("malformed", path=path, line=number, text=line, bom=bom)]
    key, value = c_trim(line[:eq]), c_trim(line[eq + 1:])
    if not key:
        return [_msg("empty_key", path=path, line=number, text=line)]
    spec = section.key(key)
    if spec is None:
        report.serial.append(_serial("unknown", section.name, key))
        return [_msg("unknown", path=path, line=number, key=key, section=section.name, bom=bom)]
    warnings = []
    if key in first_line:
        warnings.append(_msg("duplicate", path=path, line=number, key=key, first=first_line[key]))
    first_line[key] = number
    conv = convert(spec, value)
    if conv.applied:
        setattr(target, spec.field, conv.value)
        report.applied.append((key, value))
    if conv.notes:
        kind = "applied_as" if conv.applied else "value"
        warnings.append(_msg(kind, path=path, line=number, key=key, value=value,
                             notes="; ".join(conv.notes), applied=format_value(spec, conv.value)))
    return warnings


def format_section(section: SectionSpec, values: object) -> bytes:
    """The bytes saveAll writes: a title line, then key=value lines in table order."""
    lines = [section.title]
    for spec in section.keys:
        lines.append(f"{spec.key}={format_value(spec, getattr(values, spec.field))}")
        if spec.blank_after:
            lines.append("")
    return ("\n".join(lines) + "\n").encode("utf-8", "surrogateescape")


class ConfigService:
    """Load/save the runtime config files over an emulated LittleFS."""

    def __init__(self, fs: LittleFS, log: Callable[[str], None] = print) -> None:
        self.fs = fs
        self.log = log
        self.warnings: list[str] = []
        self.available = False

    def _note(self, line: str) -> None:
        """An emulator-side note (not firmware output)."""
        self.warnings.append(line)

    def _print(self, kind: str, *args: object) -> None:
        """A firmware Serial line."""
        self.log(_serial(kind, *args))

    def _begin_fs(self) -> bool:
        """beginFs_: mount (format on failure) once, create /config; prints a mount failure."""
        if self.available:
            return True
        if not self.fs.begin(format_on_fail=True):
            self._note(_msg("mount_failed"))
            self._print("mount_failed")
            return False
        if self.fs.formatted_on_mount:
            self._note(_msg("formatted"))
        if not self.fs.exists(CONFIG_DIR):
            self.fs.mkdir(CONFIG_DIR)
        self.available = True
        return True

    def begin(self) -> bool:
        """Mount with format-on-failure, create /config, write missing default files."""
        if not self._begin_fs():
            self._print("unavailable")
            return False
        self.ensure_default_files()
        return True

    def ensure_default_files(self) -> list[str]:
        """Write each missing file (wifi, motion, arena, system) with struct defaults."""
        written = []
        defaults = AppConfig()
        for section in DEFAULT_CREATION_ORDER:
            if self.fs.exists(section.path):
                continue
            if self._write(section, getattr(defaults, section.attr)):
                written.append(section.path)  # an expected first-boot step: no note
            else:
                self._note(_msg("default_failed", path=section.path))
        return written

    def load(self, cfg: AppConfig) -> bool:
        """Parse the four files into `cfg` in place; true if wifi, motion or system was parsed."""
        if not self.available:
            return False
        if not self.fs.exists(CONFIG_DIR):
            self._print("no_folder")
            return False
        loaded = False
        flags = {}
        for section in SECTIONS:
            report = self.parse_file(section, cfg)
            flags[section.name] = int(report.parsed)
            loaded |= report.parsed and section.name in LOADED_SECTIONS
        apply_empty_ssid_rule(cfg)
        self._print("summary", flags["wifi"], flags["motion"], flags["system"], flags["arena"])
        return loaded

    def reload(self, cfg: AppConfig) -> bool:
        """Serial `reload`: re-parse into the current values (no reset, no file creation)."""
        if not self._begin_fs():
            self._print("reload_failed")
            return False
        return self.load(cfg)

    def boot_load(self) -> tuple[AppConfig, bool]:
        """Boot sequence: defaults, begin, load; returns the config and whether it was loaded."""
        cfg = AppConfig()
        if not self.begin():
            return cfg, False
        return cfg, self.load(cfg)

    def parse_file(self, section: SectionSpec, cfg: AppConfig) -> ParseReport:
        """Parse one section's file into `cfg`, printing its lines and noting its warnings."""
        data = self.fs.read_bytes(section.path) if self.available else None
        if data is None:
            report = ParseReport(section.path, parsed=False)
            report.warnings.append(_msg("missing", path=section.path, section=section.name))
            report.serial.append(_serial("missing", section.path))
        else:
            report = parse_config_bytes(data, section, getattr(cfg, section.attr))
        for line in report.serial:
            self.log(line)
        self.warnings.extend(report.warnings)
        return report

    def save_all(self, cfg: AppConfig) -> bool:
        """Rewrite wifi, motion, system, arena in order; stop at the first failure."""
        if not self._begin_fs():
            return False
        if not self.fs.exists(CONFIG_DIR):
            self.fs.mkdir(CONFIG_DIR)
        for section in SECTIONS:
            if not self._write(section, getattr(cfg, section.attr)):
                self._note(_msg("save_failed", path=section.path))
                return False
        self._print("saved")
        return True

    def _write(self, section: SectionSpec, values: object) -> bool:
        """saveText_: open for write (truncate), write, close; prints its failures."""
        data = format_section(section, values)
        f = self.fs.open(section.path, "w")
        if f is None:
            self._print("open_failed", section.path)
            return False
        with f:
            n = f.write(data)
        if n != len(data):
            self._print("short_write", section.path)
            return False
        return True

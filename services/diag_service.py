"""DiagService: the firmware's serial diagnostics, which live in its USB serial shell.

The seed architecture lists "DiagService: serial diagnostics over a FreeRTOS task"; the firmware
has no such class or task (firmware-tasks.md sections 1 and 8: "DiagService does not exist").
What the firmware does instead, and what this ports, is the serial shell that loop() runs first
on every pass, in ``loopTask`` (core 1, priority 1, no lock; firmware-tasks.md section 6 step 1,
firmware-config.md section 5, main.cpp:947-1071): all pending bytes are consumed, CR ignored, LF
ends a line (256 characters kept), and each trimmed line is one command: ``list``/``config``/
``cfg``, ``help``/``?``, ``save``, ``reload``, ``key=value``, ``espnow_init``,
``regenerate_key``, ``espnow_off``, ``flash``, ``camera_on``/``camera_off`` and ``temp``, with
the lines serial-log.md lists (services/config/config_shell.py holds the parsing and texts).
Its hazards: flash writes from ``save``/``key=value`` stall both cores (H22c), ``camera_off``
blocks loop up to 5 s (H23), and it edits ``runtimeCfg`` unlocked (H14; fix ``h14`` edits and
saves under services/config/config_lock.py's mutex). No task is created, so
the seed profile's DiagService is this shell too (the seed's PoseBus read by DiagService has no
firmware counterpart and no Serial line to print, so nothing is added).
"""

from __future__ import annotations

from typing import Any

from emu.arduino import Serial, delay
from emu.espnow_air import esp_wifi_get_mac
from emu.freertos import esp_restart, vTaskDelete, xTaskCreatePinnedToCore
from emu.kernel import current_kernel
from services.config.config_lock import NO_LOCK
from services.config.config_shell import (
    SerialLineReader,
    ShellCommandKind,
    apply_set,
    espnow_off,
    espnow_provision,
    format_config_list,
    help_lines,
    parse_shell_line,
    provisioning_line,
)
from services.config.config_shell import shell_line as shell_text

SHELL_RESTART_MS = 50
CONFIG_WRITERS = frozenset({ShellCommandKind.SAVE, ShellCommandKind.RELOAD, ShellCommandKind.SET,
                            ShellCommandKind.ESPNOW_INIT, ShellCommandKind.REGENERATE_KEY,
                            ShellCommandKind.ESPNOW_OFF})
"""The commands that edit or save the running config (H14)."""
DIE_TEMP_C = 42.0  # emulation: a fixed die temperature for the `temp` command


CAMERA_COMMANDS = frozenset({ShellCommandKind.CAMERA_ON, ShellCommandKind.CAMERA_OFF})
CAM_CTL_STACK, CAM_CTL_PRIO, CAM_CTL_CORE = 4096, 1, 1  # fix h23's one-shot task (loop's peer)


class DiagService:
    """The serial shell of ``fw`` (a services.main.Firmware): `poll` once per loop() pass."""

    def __init__(self, fw: Any) -> None:
        self.fw = fw
        self.reader = SerialLineReader()
        self.lines = 0

    @staticmethod
    def _restart_after(line: str) -> None:
        """Print the shell's ``line``, wait the 50 ms the firmware waits, restart."""
        Serial.println(shell_text(line))
        delay(SHELL_RESTART_MS)
        esp_restart()

    def _camera_command(self, kind: ShellCommandKind) -> None:
        """camera_on / camera_off: the camera call (init ~120 ms; suspend waits for idle)."""
        if kind is ShellCommandKind.CAMERA_ON:
            self.fw.camera.resume()
        else:
            self.fw.camera.suspend()
        Serial.println(shell_text("camera_on" if kind is ShellCommandKind.CAMERA_ON
                                  else "camera_off"))

    def _camera_job(self, kind: ShellCommandKind) -> None:
        self._camera_command(kind)
        vTaskDelete(None)

    def poll(self) -> None:
        """Consume all pending Serial bytes; handle each completed line."""
        n = Serial.available()
        if not n:
            return
        data = bytes(Serial.read() for _ in range(n))
        for line in self.reader.feed(data):
            self.handle(line)

    def _save(self) -> bool:
        return self.fw.cfg_svc.save_all(self.fw.runtime_cfg)

    def handle(self, line: str) -> None:
        """One serial command (main.cpp:947-1056), with the firmware's lines."""
        c = parse_shell_line(line)
        if c.kind is ShellCommandKind.EMPTY:
            return
        self.lines += 1
        if c.kind in CONFIG_WRITERS:  # fix h14: edit and save under the config mutex
            with getattr(self.fw, "cfg_lock", NO_LOCK):
                self._run(c)
        else:
            self._run(c)

    def _run(self, c: Any) -> None:
        fw = self.fw
        K = ShellCommandKind
        cfg = fw.runtime_cfg
        say = Serial.println
        if c.kind is K.LIST:
            for out in format_config_list(cfg):
                say(out)
        elif c.kind is K.HELP:
            for out in help_lines():
                say(out)
        elif c.kind is K.SAVE:
            say(shell_text("saved" if self._save() else "save_failed"))
        elif c.kind is K.RELOAD:
            fw.cfg_svc.reload(cfg)
            fw.motion.configure(cfg.motion)
            say(shell_text("reloaded"))
        elif c.kind is K.SET:
            key, value = c.key or "", c.value or ""
            r = apply_set(cfg, key, value)
            if not r.ok:
                say(shell_text("unknown_key", key))
            else:
                fw.motion.configure(cfg.motion)
                if self._save():
                    say(shell_text("set_ok", key, value))
                else:
                    say(shell_text("set_save_failed", key))
        elif c.kind in (K.ESPNOW_INIT, K.REGENERATE_KEY):
            enable = c.kind is K.ESPNOW_INIT
            dev, key = espnow_provision(cfg, current_kernel().rng("espnow.keys"), enable)
            if not self._save():
                say(shell_text("espnow_init_failed" if enable else "regenerate_failed"))
                return
            say(provisioning_line(dev, key, esp_wifi_get_mac(), cfg.system.espnow_channel))
            if enable:
                self._restart_after("espnow_init_ok")
            else:
                say(shell_text("regenerate_ok"))
        elif c.kind is K.ESPNOW_OFF:
            espnow_off(cfg)
            if self._save():
                self._restart_after("espnow_off_ok")
            else:
                say(shell_text("espnow_off_failed"))
        elif c.kind is K.FLASH:
            say(shell_text("flash"))
            esp_restart()  # the ROM download mode is not emulated: a plain restart
        elif c.kind in CAMERA_COMMANDS:
            if fw.fixes.h23:  # fix h23: the camera call blocks a task of its own, not loop
                xTaskCreatePinnedToCore(self._camera_job, "cam_ctl", CAM_CTL_STACK, c.kind,
                                        CAM_CTL_PRIO, None, CAM_CTL_CORE)
            else:
                self._camera_command(c.kind)
        elif c.kind is K.TEMP:
            say(shell_text("temp", DIE_TEMP_C))
        else:
            say(shell_text("unknown_command", c.line))

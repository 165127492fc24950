"""The port's constants and FreeRTOSConfig: tick rate, priorities, cores, the spin bound, and
the config values a program may override (with ESP-IDF's defaults and Kconfig ranges).

Plain data with no kernel behaviour, so every other part of the kernel (and the FreeRTOS API
layer, through :mod:`emu.kernel`) can import it without a cycle.
"""

from __future__ import annotations

NS_PER_TICK = 1_000_000
configTICK_RATE_HZ = 1000
configMAX_PRIORITIES = 25
portMAX_DELAY = 0xFFFFFFFF
NUM_CORES = 2
tskNO_AFFINITY = 0x7FFFFFFF
#: Times in a row a core releasing a portMUX may take it back while the other core spins on it
#: (its next instructions re-enter before the spinner's compare-and-set lands); then the
#: spinner wins. Bounds the wait to about two critical sections, as on the chip.
SPIN_REWIN_LIMIT = 1

#: FreeRTOSConfig values that a program may change (``Kernel(freertos_config={...})``), with
#: ESP-IDF's default sdkconfig values and the range its Kconfig allows.
FREERTOS_CONFIG: dict[str, tuple[int, int, int]] = {
    "configTIMER_QUEUE_LENGTH": (10, 1, 1 << 16),  # CONFIG_FREERTOS_TIMER_QUEUE_LENGTH
    "configTIMER_TASK_PRIORITY": (1, 0, configMAX_PRIORITIES - 1),
    "configTIMER_TASK_STACK_DEPTH": (2048, 1536, 1 << 20),
    "configTASK_NOTIFICATION_ARRAY_ENTRIES": (1, 1, 32),
}


def _freertos_config(overrides: dict[str, int] | None) -> dict[str, int]:
    """ESP-IDF's defaults with ``overrides`` applied; a clear error for an unknown key or a
    value out of its Kconfig range."""
    cfg = {k: v[0] for k, v in FREERTOS_CONFIG.items()}
    for key, value in (overrides or {}).items():
        if key not in FREERTOS_CONFIG:
            raise ValueError(f"unknown FreeRTOS config {key!r} (known: "
                             f"{', '.join(sorted(FREERTOS_CONFIG))})")
        _, lo, hi = FREERTOS_CONFIG[key]
        if not isinstance(value, int) or isinstance(value, bool) or not lo <= value <= hi:
            raise ValueError(f"FreeRTOS config {key}={value!r} out of range {lo}..{hi}")
        cfg[key] = value
    return cfg

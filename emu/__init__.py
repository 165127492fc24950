"""The virtual machine: a deterministic dual-core FreeRTOS kernel and its firmware-facing APIs."""

from emu.errors import Finding, FreeRTOSError
from emu.kernel import Kernel, current_kernel

__all__ = ["Kernel", "Finding", "FreeRTOSError", "current_kernel"]

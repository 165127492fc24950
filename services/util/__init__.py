"""Firmware utilities (lib/util): TaskUtil, AtomicFlags."""

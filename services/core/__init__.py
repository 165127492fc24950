"""Core shared types and math of the firmware port (lib/core)."""

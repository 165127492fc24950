"""Binary images the drivers upload: deterministic placeholders of the documented size, or the
genuine vendor image when the user supplies it (the images themselves are not distributed).

`load(name, size, env)`: the bytes of file $env if it is set and has `size` bytes, else a
placeholder derived from `name` (SHAKE-256), so runs are reproducible.
"""

from __future__ import annotations

import hashlib
import os


def placeholder(name: str, size: int) -> bytes:
    """A deterministic pseudo-random image of `size` bytes."""
    return hashlib.shake_256(f"bugbot-emu placeholder {name}".encode()).digest(size)


def load(name: str, size: int, env: str) -> bytes:
    """The user's genuine image from $env (checked for size) or the placeholder."""
    path = os.environ.get(env)
    if path:
        with open(path, "rb") as f:
            data = f.read()
        if len(data) != size:
            raise ValueError(f"{env}={path}: {len(data)} bytes, expected {size}")
        return data
    return placeholder(name, size)

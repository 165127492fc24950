"""The stamp line of requirements.lock: a digest of what pyproject.toml asks to install.

`make lock` writes it (run as a script, stdlib only, so the scratch venv needs nothing); the
lock test recomputes it, so a dependency edited in pyproject.toml without `make lock` fails the
tests. Only the requirement lists count: editing tool settings does not call for a new lock.
"""

from __future__ import annotations

import hashlib
import json
import os
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PREFIX = "# resolved for pyproject.toml requirements sha256:"


def stamp(pyproject: str = os.path.join(ROOT, "pyproject.toml")) -> str:
    """The stamp line for ``pyproject``'s build, runtime and optional requirements."""
    with open(pyproject, "rb") as f:
        proj = tomllib.load(f)
    wanted = {"build-system": proj["build-system"]["requires"],
              "dependencies": proj["project"]["dependencies"],
              "optional": proj["project"].get("optional-dependencies", {})}
    blob = json.dumps(wanted, sort_keys=True, separators=(",", ":")).encode()
    return PREFIX + hashlib.sha256(blob).hexdigest()


if __name__ == "__main__":
    print(stamp())

"""requirements.lock agrees with pyproject.toml: every declared dependency is pinned to a version
its range admits, and the lock is closed (whatever a pinned package needs is pinned too)."""

from __future__ import annotations

import os
import re
import tomllib
from importlib import metadata

from packaging.markers import default_environment
from packaging.requirements import Requirement
from packaging.version import Version

from tests.lock_stamp import PREFIX, stamp

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
_PIN = re.compile(r"^([A-Za-z0-9][A-Za-z0-9._-]*)==([^\s;#]+)\s*$")


def _norm(name: str) -> str:
    return re.sub(r"[-_.]+", "-", name).lower()


def _lock() -> dict[str, Version]:
    pins: dict[str, Version] = {}
    with open(os.path.join(ROOT, "requirements.lock"), encoding="utf-8") as f:
        for n, line in enumerate(f, 1):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            m = _PIN.match(line)
            assert m, f"requirements.lock line {n}: not an exact pin: {line!r}"
            name = _norm(m.group(1))
            assert name not in pins, f"requirements.lock line {n}: {name} pinned twice"
            pins[name] = Version(m.group(2))
    return pins


def _declared() -> list[Requirement]:
    with open(os.path.join(ROOT, "pyproject.toml"), "rb") as f:
        proj = tomllib.load(f)
    reqs = [Requirement(r) for r in proj["build-system"]["requires"]]
    reqs += [Requirement(r) for r in proj["project"]["dependencies"]]
    for extra, group in sorted(proj["project"].get("optional-dependencies", {}).items()):
        if extra in ("test", "bench", "cluster"):  # what `make test` installs
            reqs += [Requirement(r) for r in group]
    return reqs


def test_lock_was_resolved_for_these_requirements() -> None:
    with open(os.path.join(ROOT, "requirements.lock"), encoding="utf-8") as f:
        stamps = [line.rstrip("\n") for line in f if line.startswith(PREFIX)]
    assert stamps == [stamp()], ("pyproject.toml's requirements changed since requirements.lock "
                                 "was resolved: run make lock")


def test_the_stamp_follows_requirements_not_settings(tmp_path) -> None:
    base = open(os.path.join(ROOT, "pyproject.toml"), encoding="utf-8").read()
    p = tmp_path / "pyproject.toml"
    p.write_text(base + "\n[tool.extra]\nx = 1\n")
    assert stamp(str(p)) == stamp()
    p.write_text(base.replace('"simpy>=4.1"', '"simpy>=4.2"'))
    assert stamp(str(p)) != stamp()


def test_every_declared_dependency_is_pinned_within_its_range() -> None:
    pins = _lock()
    for req in _declared():
        name = _norm(req.name)
        assert name in pins, f"{req} (pyproject.toml) is not in requirements.lock: run make lock"
        assert req.specifier.contains(pins[name], prereleases=True), (
            f"requirements.lock pins {name}=={pins[name]}, outside pyproject.toml's {req}")


def test_lock_is_closed_over_requirements() -> None:
    """Each pinned package's own runtime requirements (as installed) are pinned as well."""
    pins = _lock()
    env = default_environment()
    missing = []
    for name in sorted(pins):
        try:
            requires = metadata.requires(name) or []
        except metadata.PackageNotFoundError:
            continue  # build-only pins (not installed in the run environment)
        for r in requires:
            req = Requirement(r)
            if req.marker is not None and not req.marker.evaluate({**env, "extra": ""}):
                continue
            dep = _norm(req.name)
            if dep not in pins:
                missing.append(f"{name} needs {req}")
            elif not req.specifier.contains(pins[dep], prereleases=True):
                missing.append(f"{name} needs {req}, lock has {pins[dep]}")
    assert not missing, "requirements.lock is not closed: " + "; ".join(missing)


def test_makefile_installs_from_the_lock() -> None:
    with open(os.path.join(ROOT, "Makefile"), encoding="utf-8") as f:
        text = f.read()
    assert "PIP_CONSTRAINT=$(CURDIR)/$(LOCK)" in text and "LOCK := requirements.lock" in text
    assert re.search(r"^\$\(STAMP\): pyproject.toml \$\(LOCK\)$", text, re.M)

"""Every import points down: robot (the application) -> services/devices/world -> emu.

``emu`` is the virtual machine and its tools and must run any firmware, so it imports none of
the BugBot packages; the firmware port, the chips and the world never import the application.
Checked on the source (every import statement, lazy ones included), not on what a run loads.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
OURS = ("emu", "devices", "services", "world", "robot")
ALLOWED = {
    "emu": {"emu"},
    "devices": {"devices", "emu"},
    "services": {"services", "devices", "emu"},
    "world": {"world", "emu"},
    "robot": set(OURS),
}


def _imported_packages(path: Path) -> set[tuple[str, int]]:
    """The first-party top-level packages ``path`` imports, with the line of each import."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), filename=str(path))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found |= {(n.split(".")[0], node.lineno) for n in names if n.split(".")[0] in OURS}
    return found


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_imports_point_down(package: str) -> None:
    bad = [f"{p.relative_to(ROOT)}:{line} imports {name}"
           for p in sorted((ROOT / package).rglob("*.py"))
           for name, line in sorted(_imported_packages(p))
           if name not in ALLOWED[package]]
    assert not bad, "\n".join(bad)


def test_the_checker_sees_lazy_imports(tmp_path: Path) -> None:
    src = tmp_path / "m.py"
    src.write_text("def f():\n    from services.main import make_app\n    import robot.cli\n")
    assert _imported_packages(src) == {("services", 2), ("robot", 3)}

"""The package rules (docs/architecture.md), read from the imports of every module."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).parents[1]
OURS = ("agents", "comms", "logs", "fleet")


def imports(package: str) -> dict[str, set[str]]:
    """module path -> the top-level packages of ours it imports (at any depth in the file)."""
    out: dict[str, set[str]] = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        got: set[str] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else [node.module or ""]
                if isinstance(node, ast.ImportFrom) and node.level == 0
                else []
            )
            got |= {n.split(".")[0] for n in names if n.split(".")[0] in OURS}
        out[str(path.relative_to(ROOT))] = got
    return out


@pytest.mark.parametrize(
    ("package", "allowed"),
    [("agents", {"agents"}), ("comms", {"comms"}), ("logs", {"logs", "comms", "agents"})],
)
def test_a_package_imports_only_what_its_rule_allows(package: str, allowed: set[str]) -> None:
    bad = {m: sorted(p - allowed) for m, p in imports(package).items() if p - allowed}
    assert not bad, bad
    assert len(imports(package)) > 5  # the scan found the package


def test_no_wing_of_fleet_imports_the_command_line() -> None:
    for path in (ROOT / "fleet").rglob("*.py"):
        if path.name in ("cli.py", "__main__.py"):
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                assert not node.module.startswith("fleet.cli"), path

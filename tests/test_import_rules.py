"""The packages' import rules (ARCHITECTURE.md, "Packages and import rules"), read from the sources' import
statements (every one, also those inside functions)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OURS = {"frames", "packing", "sim", "flightstack", "positioning", "logs", "groundstation", "formation", "quadstack"}
#: package -> the packages of ours it may import (besides itself)
ALLOWED = {
    "packing": set(),
    "frames": set(),
    "sim": {"frames", "packing"},
    "flightstack": {"frames", "packing"},
    "logs": {"frames", "packing"},
    "formation": set(),
    "groundstation": {"frames", "logs", "formation"},
}


def imported_packages(path: Path) -> set[str]:
    """The top-level packages of ours that a module imports."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found |= {name.split(".")[0] for name in names} & OURS
    return found


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_package_imports_only_what_it_may(package):
    offenders = {}
    for path in sorted((ROOT / package).rglob("*.py")):
        extra = imported_packages(path) - ALLOWED[package] - {package}
        if extra:
            offenders[str(path.relative_to(ROOT))] = sorted(extra)
    assert offenders == {}


def test_the_rule_reader_sees_imports_inside_functions(tmp_path):
    module = tmp_path / "m.py"
    module.write_text("import numpy\ndef f():\n    from flightstack.params import ParamRegistry\n    import sim.world\n")
    assert imported_packages(module) == {"flightstack", "sim"}

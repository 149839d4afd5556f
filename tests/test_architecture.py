"""The code's shape, as docs/architecture.md draws it: commands are thin (none imports another), the packages
import downwards only, and no module imports another's private names. Read from the source (AST), not run."""

import ast
from pathlib import Path

import pytest

QNAV = Path(__file__).resolve().parents[1] / "qnav"
MODULES = sorted(QNAV.rglob("*.py"))
SHARED = {"app", "schema", "help"}  # what the commands share in qnav/cli; every other module there is a command's
LAYERS = {  # a package imports only from lower layers (and from itself); `qnav` alone is the version
    "cpu": -1,  # qnav/cpu.py, a module: the machine (flags, C libraries, MKL's kernels), beneath all, without torch
    "sim": 0,
    "brains": 0,
    "envs": 1,
    "planning": 1,
    "agents": 2,
    "baselines": 3,
    "eval": 4,
    "tracking": 5,
    "training": 6,
    "cli": 7,
}


def imports(path: Path) -> list[tuple[str, str | None, int]]:
    """(module, name or None, line) for every import in the file, those inside functions included."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(alias.name, None, node.lineno) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:  # relative: resolved against the file's package
                package = path.relative_to(QNAV.parent).with_suffix("").parts[: -node.level]
                base = ".".join([*package, base] if base else package)
            found += [(base, alias.name, node.lineno) for alias in node.names]
    return found


def where(path: Path) -> str:
    return str(path.relative_to(QNAV.parent))


def test_the_scan_sees_the_modules():
    assert len(MODULES) > 40 and QNAV / "cli" / "train.py" in MODULES


def test_no_command_imports_another_command():
    offences = []
    for path in (QNAV / "cli").glob("*.py"):
        for module, name, line in imports(path):
            submodule = module == "qnav.cli" and name and (QNAV / "cli" / f"{name}.py").exists()
            target = f"{module}.{name}" if submodule else module  # `from qnav.cli import main`: the package's
            if target.startswith("qnav.cli.") and target.split(".")[2] not in SHARED:
                offences.append(f"{where(path)}:{line} imports {target}")
    assert offences == [], "commands share only app, schema and help:\n" + "\n".join(offences)


def private(part: str | None) -> bool:
    return bool(part) and part.startswith("_") and not part.startswith("__")


def test_no_module_imports_a_private_name():
    offences = []
    for path in MODULES:  # `from x import _name` anywhere; a private module of qnav's own too
        for module, name, line in imports(path):
            own_private_module = module.startswith("qnav") and any(private(p) for p in module.split("."))
            if private(name) or own_private_module:
                offences.append(f"{where(path)}:{line} imports {module}.{name}")
    assert offences == [], "\n".join(offences)


@pytest.mark.parametrize("package", sorted(LAYERS))
def test_packages_import_only_from_lower_layers(package):
    offences = []
    for path in (QNAV / package).rglob("*.py"):
        for module, _, line in imports(path):
            parts = module.split(".")
            if parts[0] != "qnav" or len(parts) == 1 or parts[1] == package:
                continue
            if parts[1] not in LAYERS or LAYERS[parts[1]] >= LAYERS[package]:
                offences.append(f"{where(path)}:{line} imports {module}")
    assert offences == [], "\n".join(offences)

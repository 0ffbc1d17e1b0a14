"""The layering of ARCHITECTURE.md, enforced on the source: a forbidden import fails here."""

from __future__ import annotations

import ast
import importlib.metadata
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
LAYERS = ("core", "transports", "web", "app")
IO_LIBRARIES = {
    "viser",
    "zenoh",
    "pymavlink",
    "socket",
    "threading",
    "asyncio",
    "time",
    "subprocess",
    "requests",
}
ALLOWED = {
    "core": set(),
    "transports": {"core"},
    "web": {"core"},
    "app": {"core", "transports", "web"},
}


def imported_modules(path: Path) -> list[tuple[int, str]]:
    tree = ast.parse(path.read_text(), filename=str(path))
    found: list[tuple[int, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            found.append((node.lineno, node.module))
    return found


def violations(layer: str, root: Path = ROOT) -> list[str]:
    bad: list[str] = []
    for path in sorted((root / layer).rglob("*.py")):
        for lineno, module in imported_modules(path):
            top = module.split(".")[0]
            if top in LAYERS and top != layer and top not in ALLOWED[layer]:
                bad.append(f"{path.relative_to(root)}:{lineno} imports {module}")
            if layer == "core" and top in IO_LIBRARIES:
                bad.append(f"{path.relative_to(root)}:{lineno} imports I/O library {module}")
    return bad


@pytest.mark.parametrize("layer", LAYERS)
def test_layer_imports_only_what_it_may(layer: str) -> None:
    assert violations(layer) == []


def test_checker_catches_a_forbidden_import(tmp_path: Path) -> None:
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "bad.py").write_text("import zenoh\nfrom web.dashboard import x\n")
    (tmp_path / "web").mkdir()
    (tmp_path / "web" / "bad.py").write_text("from transports import zenoh_link\n")
    assert len(violations("core", tmp_path)) == 2
    assert len(violations("web", tmp_path)) == 1


def test_no_other_distribution_provides_our_top_level_packages() -> None:
    owners: dict[str, set[str]] = {}
    for dist in importlib.metadata.distributions():
        top = dist.read_text("top_level.txt") or ""
        names = set(top.split())
        for f in dist.files or []:
            parts = Path(str(f)).parts
            if len(parts) > 1 and parts[1] == "__init__.py":
                names.add(parts[0])
        for name in names & set(LAYERS):
            owners.setdefault(name, set()).add(dist.metadata["Name"])
    clashes = {n: d for n, d in owners.items() if d - {"swingfree"}}
    assert clashes == {}, f"other distributions also provide {clashes}"


def test_no_utils_modules() -> None:
    names = {p.stem for layer in LAYERS for p in (ROOT / layer).rglob("*.py")}
    assert not names & {"utils", "helpers", "helper", "misc"}

"""The layering of docs/architecture.md, enforced on the source: a forbidden import fails here."""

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
    "foxglove",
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


def test_only_the_protocol_module_imports_pymavlink() -> None:
    # MAVLINK20 must be set before pymavlink's first import: transports/mavlink_protocol.py does it
    importers = {
        path.relative_to(ROOT).as_posix()
        for layer in LAYERS
        for path in (ROOT / layer).rglob("*.py")
        for _, module in imported_modules(path)
        if module.split(".")[0] == "pymavlink"
    }
    assert importers == {"transports/mavlink_protocol.py"}


#: The modules that may import foxglove-sdk: the scene builder and the live server (issue 26).
FOXGLOVE_IMPORTERS = {"transports/foxglove_scene.py", "transports/foxglove_link.py"}


def test_only_the_scene_and_the_live_server_import_foxglove() -> None:
    importers = {
        path.relative_to(ROOT).as_posix()
        for layer in LAYERS
        for path in (ROOT / layer).rglob("*.py")
        for _, module in imported_modules(path)
        if module.split(".")[0] == "foxglove"
    }
    assert "transports/foxglove_scene.py" in importers
    assert importers <= FOXGLOVE_IMPORTERS, importers - FOXGLOVE_IMPORTERS


MAX_LINES = 500


def long_files(root: Path = ROOT) -> list[str]:
    """The .py files of the layers with more than MAX_LINES lines, as ``path: lines``."""
    found: list[str] = []
    for layer in LAYERS:
        for path in sorted((root / layer).rglob("*.py")):
            lines = len(path.read_text().splitlines())
            if lines > MAX_LINES:
                found.append(f"{path.relative_to(root).as_posix()}: {lines}")
    return found


def test_no_file_over_500_lines() -> None:
    assert long_files() == []


def test_size_check_catches_a_long_file(tmp_path: Path) -> None:
    (tmp_path / "web").mkdir()
    (tmp_path / "web" / "long.py").write_text("x = 1\n" * (MAX_LINES + 1))
    (tmp_path / "web" / "short.py").write_text("x = 1\n" * MAX_LINES)
    assert long_files(tmp_path) == [f"web/long.py: {MAX_LINES + 1}"]


def module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def import_graph(root: Path = ROOT) -> dict[str, set[str]]:
    """Module -> the project modules it imports (at module level or inside functions: a lazy import that
    closes a circle is still a circle). ``from pkg import name`` counts as importing ``pkg.name`` when that
    is a module of ours, else ``pkg``."""
    paths = {module_name(p, root): p for layer in LAYERS for p in sorted((root / layer).rglob("*.py"))}
    graph: dict[str, set[str]] = {}
    for name, path in paths.items():
        edges: set[str] = set()
        tree = ast.parse(path.read_text(), filename=str(path))
        for node in ast.walk(tree):
            targets: list[str] = []
            if isinstance(node, ast.Import):
                targets = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [f"{node.module}.{alias.name}" for alias in node.names]
                targets = [t if t in paths else node.module for t in targets]
            edges |= {t for t in targets if t in paths and t != name}
        graph[name] = edges
    return graph


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    cycles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                cycles.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return cycles


def test_no_import_cycles() -> None:
    assert import_cycles(import_graph()) == []


def test_cycle_check_catches_a_planted_cycle(tmp_path: Path) -> None:
    (tmp_path / "app").mkdir()
    (tmp_path / "app" / "a.py").write_text("from app.b import f\n")
    (tmp_path / "app" / "b.py").write_text("def f():\n    from app import c\n")  # a lazy import closes it
    (tmp_path / "app" / "c.py").write_text("import app.a\n")
    (tmp_path / "app" / "d.py").write_text("from app.a import x\n")  # on a path into the cycle, not in it
    assert import_cycles(import_graph(tmp_path)) == [["app.a", "app.b", "app.c"]]


# The folders of app/, highest first (docs/architecture.md): a folder imports only folders after it, and every
# folder may import the base modules. cli.py is the composition root; nothing else stays loose in app/.
APP_FOLDERS = ("commands", "ground", "batch", "replay", "lab", "station", "sim", "recording")
APP_BASE = {"config", "errors"}
APP_ROOT = {"cli"}


def folder_of(module: str) -> str:
    """``app.station.station`` -> ``station``; ``app.config`` -> ``config``."""
    return module.split(".")[1] if module.count(".") >= 1 else ""


def folder_violations(root: Path = ROOT) -> list[str]:
    """Every import in app/ that runs up the folder order, and every module loose at app/'s top."""
    bad: list[str] = []
    rank = {name: i for i, name in enumerate(APP_FOLDERS)}
    for path in sorted((root / "app").iterdir()):
        if path.is_dir() and (path / "__init__.py").exists() and path.name not in rank:
            bad.append(f"app/{path.name}/ is not in the folder order")
        elif path.suffix == ".py" and path.stem not in APP_BASE | APP_ROOT | {"__init__"}:
            bad.append(f"app/{path.name} is loose at the top of app/")
    for module, imports in sorted(import_graph(root).items()):
        if not module.startswith("app.") or folder_of(module) in APP_ROOT:
            continue
        here = folder_of(module)
        for target in sorted(imports):
            there = folder_of(target) if target.startswith("app.") else ""
            if not there or there == here or there in APP_BASE:
                continue
            if here in APP_BASE or there in APP_ROOT or rank.get(there, -1) <= rank.get(here, len(rank)):
                bad.append(f"{module} imports {target}, above it")
    return bad


def test_app_folders_import_only_downwards() -> None:
    assert folder_violations() == []


def test_folder_check_catches_an_upward_import(tmp_path: Path) -> None:
    for folder in ("station", "sim"):
        (tmp_path / "app" / folder).mkdir(parents=True)
        (tmp_path / "app" / folder / "__init__.py").write_text("")
    (tmp_path / "app" / "__init__.py").write_text("")
    (tmp_path / "app" / "config.py").write_text("from app.sim.plant import p\n")  # the base reaches up
    (tmp_path / "app" / "station" / "loop.py").write_text("from app.sim.plant import p\n")  # downwards: fine
    (tmp_path / "app" / "sim" / "plant.py").write_text("def p():\n    from app.station import loop\n")
    (tmp_path / "app" / "loose.py").write_text("")
    assert folder_violations(tmp_path) == [
        "app/loose.py is loose at the top of app/",
        "app.config imports app.sim.plant, above it",
        "app.sim.plant imports app.station.loop, above it",
    ]

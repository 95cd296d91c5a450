"""The floors of docs/ARCHITECTURE.md: every import inside the package points to a lower floor.

Function-level imports count too. A new room (a module or subpackage directly under
``magslam_warp``) must be given a floor in :data:`FLOORS` (and in docs/ARCHITECTURE.md).
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FLOORS = [  # bottom first; rooms on one floor may not import each other, except on the base floor
    ["errors", "atomic", "warp_setup", "modes", "recording", "runs_file", "npz_check", "devices", "__init__"],
    ["kernels"],
    ["ros2"],
    ["io", "sim"],
    ["engine"],
    ["evaluation"],
    ["report"],
    ["writers"],
    ["run"],
    ["sweep"],
    ["cli"],
]
LEVEL = {room: i for i, rooms in enumerate(FLOORS) for room in rooms}
SOURCES = {"": ROOT / "magslam_warp", "kernels": ROOT / "kernels", "cli": ROOT / "cli"}


def modules() -> dict[str, Path]:
    """Dotted name (under magslam_warp) -> file, for the package and the two mapped folders."""
    out = {}
    for prefix, folder in SOURCES.items():
        for f in folder.rglob("*.py"):
            parts = [p for p in f.relative_to(folder).with_suffix("").parts if p != "__init__"]
            name = ".".join(["magslam_warp", *([prefix] if prefix else []), *parts])
            out[name] = f
    return out


def room(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def imports(name: str, path: Path) -> set[str]:
    """Every magslam_warp module that ``path`` imports, at any level of the file."""
    out = set()
    package = name.split(".") if path.name == "__init__.py" else name.split(".")[:-1]
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = ".".join(package[:len(package) - node.level + 1]) if node.level else ""
            module = ".".join(p for p in (base, node.module or "") if p)
            out.add(module)
            out.update(f"{module}.{a.name}" for a in node.names)
    return {m for m in out if m == "magslam_warp" or m.startswith("magslam_warp.")}


def test_every_room_has_a_floor():
    rooms = {room(m) for m in modules()}
    missing = sorted(rooms - set(LEVEL))
    assert not missing, f"give these rooms a floor in tests/test_layout.py and docs/ARCHITECTURE.md: {missing}"


def test_every_import_points_down():
    mods = modules()
    upward = []
    for name, path in sorted(mods.items()):
        here = room(name)
        for target in sorted(imports(name, path)):
            while target not in mods and "." in target:       # from pkg.mod import function
                target = target.rpartition(".")[0]
            there = room(target)
            if target not in mods or there == here or there not in LEVEL or here not in LEVEL:
                continue
            if LEVEL[there] > LEVEL[here] or (LEVEL[there] == LEVEL[here] and LEVEL[here] > 0):
                upward.append(f"{name} -> {target}")
    assert not upward, "imports that do not point down:\n" + "\n".join(upward)


def test_the_check_sees_an_upward_import(tmp_path, monkeypatch):
    """The checker itself: an engine module importing the sweep is reported."""
    fake = tmp_path / "magslam_warp"
    (fake / "engine").mkdir(parents=True)
    (fake / "sweep").mkdir()
    (fake / "engine" / "bad.py").write_text("from magslam_warp.sweep.plan import SweepConfig\n")
    (fake / "sweep" / "plan.py").write_text("import magslam_warp.engine.bad\n")
    monkeypatch.setitem(SOURCES, "", fake)
    monkeypatch.setitem(SOURCES, "kernels", tmp_path / "none")
    monkeypatch.setitem(SOURCES, "cli", tmp_path / "none")
    mods = modules()
    assert imports("magslam_warp.engine.bad", mods["magslam_warp.engine.bad"]) >= {"magslam_warp.sweep.plan"}
    try:
        test_every_import_points_down()
    except AssertionError as exc:
        assert "magslam_warp.engine.bad -> magslam_warp.sweep.plan" in str(exc)
    else:
        raise AssertionError("the upward import was not reported")

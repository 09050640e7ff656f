"""The package's folders are its architecture: imports only point down the layers."""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "src" / "cloud2grid"

#: layer → the cloud2grid layers its modules may import (besides their own)
ALLOWED: dict[str, set[str]] = {
    "core": set(),
    "kernels": set(),
    "frames": {"core", "kernels"},
    "io": {"core", "kernels", "frames"},
    "ros": {"core", "kernels", "frames"},
    "methods": {"core", "kernels", "frames"},
    "synthetic": {"core", "frames"},
    "fusion": {"core", "kernels", "frames", "methods"},
    "pipelines": {"core", "kernels", "frames", "io", "ros", "methods", "fusion"},
    "nodes": {"core", "kernels", "frames", "io", "ros", "methods", "fusion", "pipelines"},
    "cli": {"core", "kernels", "frames", "io", "ros", "methods", "fusion", "pipelines", "nodes", "synthetic"},
}
#: top-level modules (the lazy package entry points)
ROOT_OK = {"__init__.py", "__main__.py", "py.typed"}


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        else:
            continue
        for n in names:
            parts = n.split(".")
            if parts[0] == "cloud2grid" and len(parts) > 1:
                out.add(parts[1])
    return out


def test_no_flat_modules_beside_the_packages() -> None:
    flat = sorted(p.name for p in PKG.iterdir() if p.is_file() and p.name not in ROOT_OK)
    assert flat == [], f"modules outside the layer packages: {flat}"
    layers = {p.name for p in PKG.iterdir() if p.is_dir() and (p / "__init__.py").exists()}
    assert layers <= set(ALLOWED), f"packages with no place in the layering: {layers - set(ALLOWED)}"


def test_imports_point_down() -> None:
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG)
        if len(rel.parts) == 1:
            continue
        layer = rel.parts[0]
        for target in _imports(path) - {layer}:
            if target not in ALLOWED[layer]:
                bad.append(f"{rel} imports cloud2grid.{target}")
    assert bad == [], "\n".join(bad)


def test_kernels_take_arrays_only() -> None:
    """Kernels import nothing of the library but other kernels (no PointCloud, GridSpec, errors)."""
    for path in (PKG / "kernels").glob("*.py"):
        assert _imports(path) <= {"kernels"}, path.name

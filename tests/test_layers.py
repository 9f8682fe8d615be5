"""The layers import downwards only, and the distribution installs the one ``telemap`` name.

The import graph is read from the sources with :mod:`ast` (every ``import``, at module
level or inside a function, since a lazy import is still a dependency), so the rule holds
for code paths no other test happens to run.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

LAYERS: dict[str, int] = {
    "telemap": 0,  # the package root: errors, units, rate, signals
    "telemap.mapping": 1,
    "telemap.protocol": 1,
    "telemap.robot": 1,
    "telemap.core": 2,
    "telemap.local_site": 3,
    "telemap.remote_site": 3,
    "telemap.cli": 4,
}
ENTRY_POINTS = {"telemap.__main__"}  # ``python -m telemap`` is the command line's door


def _package_dirs() -> dict[str, Path]:
    import tomllib

    pyproject = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return {pkg: ROOT / d for pkg, d in pyproject["tool"]["setuptools"]["package-dir"].items()}


def _layer(module: str) -> tuple[str, int]:
    """The package (longest known prefix) a telemap module belongs to, and its layer."""
    best = max((p for p in LAYERS if module == p or module.startswith(p + ".")), key=len)
    return best, LAYERS[best]


def _modules() -> dict[str, Path]:
    found: dict[str, Path] = {}
    for pkg, folder in _package_dirs().items():
        for path in folder.glob("*.py"):
            name = pkg if path.stem == "__init__" else f"{pkg}.{path.stem}"
            found[name] = path
    return found


def _imports(module: str, path: Path) -> set[str]:
    tree = ast.parse(path.read_text(), str(path))
    is_pkg = path.stem == "__init__"
    out: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: resolve against this module's package
                base = module.split(".")
                base = base if is_pkg else base[:-1]
                base = base[: len(base) - node.level + 1]
                target = ".".join([*base, node.module] if node.module else base)
            else:
                target = node.module or ""
            out.add(target)
            out.update(f"{target}.{a.name}" for a in node.names)
    return {m for m in out if m == "telemap" or m.startswith("telemap.")}


def test_every_folder_is_a_known_layer() -> None:
    """Every layer has its folder; any other package is a sub-folder of a layer's package."""
    dirs = _package_dirs()
    assert set(LAYERS) <= set(dirs)
    for pkg, folder in dirs.items():
        parent = pkg.rsplit(".", 1)[0]
        assert pkg in LAYERS or (parent in dirs and folder.parent == dirs[parent]), pkg
    assert len(_modules()) > 40  # the walk found the sources


def test_no_module_imports_from_a_layer_above_or_a_sibling_of_layer_one() -> None:
    known = _modules()
    bad: list[str] = []
    for module, path in sorted(known.items()):
        if module in ENTRY_POINTS:
            continue
        pkg, layer = _layer(module)
        for target in sorted(_imports(module, path)):
            if target not in known and target.rsplit(".", 1)[0] not in known:
                continue  # ``from telemap.x import name``: the module part is checked too
            tpkg, tlayer = _layer(target)
            if tlayer > layer or (tlayer == layer == 1 and tpkg != pkg):
                bad.append(f"{module} (layer {layer}) imports {target} (layer {tlayer})")
    assert bad == []


def test_the_rule_would_catch_an_upward_import(tmp_path: Path) -> None:
    path = tmp_path / "errors.py"
    path.write_text("def f():\n    from telemap.cli import main\n    from ..core import tick\n")
    found = _imports("telemap.mapping.errors", path)
    assert "telemap.cli.main" in found
    assert "telemap.core.tick" in found
    assert _layer("telemap.cli.main")[1] > _layer("telemap.mapping.errors")[1]


def test_the_import_name_is_the_installed_namespace() -> None:
    """Tests and tools import the installed package, never a shadowing source folder."""
    import telemap.mapping

    assert Path(telemap.__file__).resolve() == ROOT / "base" / "__init__.py"
    assert Path(telemap.mapping.__file__).resolve() == ROOT / "mapping" / "__init__.py"
    for generic in ("mapping", "protocol", "robot", "local_site", "remote_site", "core", "cli"):
        assert generic not in sys.modules


@pytest.mark.slow
def test_the_wheel_installs_only_the_telemap_name(tmp_path: Path) -> None:
    """Build the real wheel; its files are ``telemap/...`` and its dist-info, nothing else.

    Then install it (no dependencies: they are this interpreter's) into a folder of its own
    and import it from there, away from the checkout, as a non-editable user would.
    """
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q",
         "-w", str(tmp_path), str(ROOT)],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    (wheel,) = tmp_path.glob("telemap-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert {t for t in tops if not t.endswith(".dist-info")} == {"telemap"}
    top_level = next(n for n in names if n.endswith(".dist-info/top_level.txt"))
    assert zipfile.ZipFile(wheel).read(top_level).decode().split() == ["telemap"]
    for expected in (
        "telemap/mapping/locally_linear.py",
        "telemap/local_site/site.py",
        "telemap/robot/scenes/pick-and-place.toml",
        "telemap/cli/__init__.py",
    ):
        assert expected in names
    assert any(n.startswith("telemap/robot/_native") and n.endswith(".so") for n in names)
    target = tmp_path / "site"
    subprocess.run(
        [sys.executable, "-m", "pip", "install", "--no-deps", "-q", "--target", str(target),
         str(wheel)],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    probe = (
        "import sys; sys.path.insert(0, sys.argv[1]); "
        "import telemap.mapping, telemap.robot.native as n, telemap.cli; "
        "from telemap.mapping import LocallyLinearMapping; "
        "print(telemap.mapping.__file__, n.BACKEND)"
    )
    out = subprocess.run(
        [sys.executable, "-P", "-c", probe, str(target)],
        cwd=ROOT,  # the checkout's folders must not be what is imported
        capture_output=True, text=True, check=True, timeout=120,
    )  # fmt: skip
    path, backend = out.stdout.split()
    assert Path(path).is_relative_to(target)
    assert backend == "c"

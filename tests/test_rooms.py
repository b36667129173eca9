"""Rooms and doors (design.md): which package rooms may import which.

* ``core`` imports neither Qt, OpenGL, the command line (``argparse``, ``btfstudio.cli``,
  ``btfstudio.commands``), ``app``, ``render`` nor ``hardware``;
* ``hardware`` imports neither Qt, OpenGL, ``app``, ``render``, ``commands`` nor ``cli``;
* ``render`` imports neither Qt nor ``app``;
* ``batch`` (between core and the command line) imports neither Qt, OpenGL, the command line nor ``app``.

Every import counts, at module level or inside a function, absolute or relative, and so does a hidden one:
``importlib.import_module("btfstudio.commands.info")`` or ``__import__(...)`` with a literal name.
``from btfstudio import cli`` counts as importing ``btfstudio.cli``.
"""
import ast
from pathlib import Path

import pytest

import btfstudio

ROOT = Path(btfstudio.__file__).parent
QT = ("PySide6", "PyQt5", "PyQt6", "shiboken6", "pyqtgraph")
GL = ("moderngl", "OpenGL", "glcontext")
CLI = ("argparse", "btfstudio.cli", "btfstudio.commands")
RULES = {
    "core": QT + GL + CLI + ("btfstudio.app", "btfstudio.render", "btfstudio.hardware"),
    "hardware": QT + GL + ("btfstudio.app", "btfstudio.render", "btfstudio.commands", "btfstudio.cli"),
    "render": QT + ("btfstudio.app",),
    "batch": QT + GL + CLI + ("btfstudio.app",),
}
FORBIDDEN_IN_CORE = RULES["core"]


def _imports(path, root=ROOT):
    """Every module name ``path`` imports (relative imports resolved against the package path)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    pkg_parts = (root.name,) + path.relative_to(root).with_suffix("").parts
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:  # resolve relative imports against the package path
                mod = ".".join(pkg_parts[:-node.level] + ((mod,) if mod else ()))
            yield mod
            for a in node.names:            # `from btfstudio import cli` imports btfstudio.cli
                if a.name != "*":
                    yield f"{mod}.{a.name}"
        elif isinstance(node, ast.Call):   # hidden imports: importlib.import_module("x"), __import__("x")
            f = node.func
            name = f.attr if isinstance(f, ast.Attribute) else f.id if isinstance(f, ast.Name) else None
            if name in ("import_module", "__import__") and node.args and isinstance(node.args[0], ast.Constant) \
                    and isinstance(node.args[0].value, str):
                yield node.args[0].value


def _violations(room, forbidden, root=ROOT):
    bad = []
    for f in sorted((root / room).rglob("*.py")):
        for name in _imports(f, root):
            if any(name == x or name.startswith(x + ".") for x in forbidden):
                bad.append(f"{f.relative_to(root)} imports {name}")
    return sorted(set(bad))


@pytest.mark.parametrize("room", sorted(RULES))
def test_room_imports_only_what_it_may(room):
    assert _violations(room, RULES[room]) == []


# Each kind of forbidden import, written into a throw-away package tree: the checker must catch every one.
CASES = [
    ("core", "probe.py", "from PySide6 import QtCore\n", "PySide6"),
    ("core", "probe.py", "import moderngl\n", "moderngl"),
    ("core", "probe.py", "import argparse\n", "argparse"),
    ("core", "probe.py", "def f():\n    from argparse import ArgumentParser\n", "argparse"),
    ("core", "probe.py", "from btfstudio.commands import info\n", "btfstudio.commands"),
    ("core", "models/probe.py", "from ...commands import info\n", "btfstudio.commands.info"),
    ("core", "probe.py", "from btfstudio import cli\n", "btfstudio.cli"),
    ("core", "probe.py", "from .. import cli\n", "btfstudio.cli"),
    ("core", "probe.py", "import btfstudio.app.widgets\n", "btfstudio.app.widgets"),
    ("core", "probe.py", "from ..render.reflectance import GLModel\n", "btfstudio.render.reflectance"),
    ("core", "probe.py", "from ..hardware import capture\n", "btfstudio.hardware"),
    ("core", "probe.py", "import importlib\nimportlib.import_module('btfstudio.commands.info')\n",
     "btfstudio.commands.info"),
    ("core", "probe.py", "__import__('btfstudio.cli')\n", "btfstudio.cli"),
    ("core", "sub/__init__.py", "from ... import app\n", "btfstudio.app"),
    ("hardware", "probe.py", "from ..cli import main\n", "btfstudio.cli"),
    ("hardware", "probe.py", "from ..commands import info as _info\n", "btfstudio.commands"),
    ("hardware", "probe.py", "from ..app.jobs import Job\n", "btfstudio.app.jobs"),
    ("hardware", "probe.py", "from btfstudio.render import reflectance\n", "btfstudio.render"),
    ("hardware", "probe.py", "import pyqtgraph\n", "pyqtgraph"),
    ("render", "probe.py", "from PySide6.QtGui import QImage\n", "PySide6"),
    ("render", "probe.py", "from ..app.widgets import ImageCanvas\n", "btfstudio.app.widgets"),
    ("batch", "probe.py", "from ..commands.batch import StageBars\n", "btfstudio.commands.batch"),
    ("batch", "probe.py", "from PySide6.QtCore import QTimer\n", "PySide6"),
]


@pytest.mark.parametrize("room,rel,source,caught", CASES)
def test_rooms_check_catches_each_kind_of_forbidden_import(tmp_path, room, rel, source, caught):
    pkg = tmp_path / "btfstudio"
    f = pkg / room / rel
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text("import numpy\nfrom . import errors\n" + source)
    bad = _violations(room, RULES[room], root=pkg)
    assert bad and all(b.startswith(f"{room}/{rel} imports ") for b in bad), bad
    assert any(b.split(" imports ")[1].startswith(caught) for b in bad), bad


def test_rooms_check_passes_allowed_imports(tmp_path):
    pkg = tmp_path / "btfstudio"
    (pkg / "core" / "models").mkdir(parents=True)
    (pkg / "core" / "models" / "ok.py").write_text(
        "import numpy\nfrom ..errors import InputError\nfrom ... import core\nfrom .. import store\n"
        "import importlib\nimportlib.import_module('btfstudio.core.geometry')\n")
    (pkg / "render").mkdir()
    (pkg / "render" / "ok.py").write_text("import moderngl\nfrom ..core.geometry import sph_to_vec_deg\n")
    assert _violations("core", RULES["core"], root=pkg) == []
    assert _violations("render", RULES["render"], root=pkg) == []

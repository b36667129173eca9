"""Rooms and doors: core imports neither Qt, OpenGL, app nor hardware; hardware does not import app; batch
(between core and the command line) imports neither Qt nor the command line."""
import ast
from pathlib import Path

import btfstudio

ROOT = Path(btfstudio.__file__).parent
FORBIDDEN_IN_CORE = ("PySide6", "PyQt5", "PyQt6", "shiboken6", "pyqtgraph", "moderngl", "OpenGL", "glcontext",
                     "btfstudio.app", "btfstudio.hardware")


def _imports(path):
    tree = ast.parse(path.read_text(), filename=str(path))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield a.name
        elif isinstance(node, ast.ImportFrom):
            mod = node.module or ""
            if node.level:  # resolve relative imports against the package path
                pkg = path.relative_to(ROOT.parent).with_suffix("").parts[:-node.level]
                mod = ".".join(pkg + ((mod,) if mod else ()))
            yield mod


def _violations(room, forbidden, root=ROOT):
    bad = []
    for f in (root / room).rglob("*.py"):
        for name in _imports(f):
            if any(name == x or name.startswith(x + ".") for x in forbidden):
                bad.append(f"{f.relative_to(root)} imports {name}")
    return bad


def test_core_imports_no_gui_or_gl():
    assert _violations("core", FORBIDDEN_IN_CORE) == []


def test_hardware_does_not_import_app():
    assert _violations("hardware", ("btfstudio.app", "PySide6", "pyqtgraph", "moderngl")) == []


def test_batch_imports_no_gui_nor_command_line():
    assert _violations("batch", FORBIDDEN_IN_CORE + ("btfstudio.commands", "btfstudio.cli", "argparse")) == []


def test_rooms_check_can_fail(tmp_path):
    (tmp_path / "core").mkdir()
    (tmp_path / "core" / "probe.py").write_text("import numpy\nfrom PySide6 import QtCore\n")
    assert _violations("core", FORBIDDEN_IN_CORE, root=tmp_path) == ["core/probe.py imports PySide6"]

"""The packaging files are consistent with the package (PyInstaller itself is not run in tests)."""
from __future__ import annotations

import ast
import configparser
import xml.etree.ElementTree as ET
from pathlib import Path

import btfstudio

REPO = Path(__file__).resolve().parents[2]
PKG = Path(btfstudio.__file__).resolve().parent


def test_desktop_entry():
    cp = configparser.RawConfigParser(interpolation=None)
    cp.optionxform = str
    cp.read(REPO / "packaging" / "btfstudio.desktop", encoding="utf-8")
    e = cp["Desktop Entry"]
    assert e["Type"] == "Application" and e["Name"] == "BTF Studio"
    assert e["Exec"].split()[:2] == ["btfstudio", "gui"]
    assert e["Icon"] == "btfstudio" and (PKG / "resources" / "icons" / f"{e['Icon']}.svg").exists()
    assert e["Categories"].endswith(";") and e["Terminal"] == "false"


def test_icon_is_svg():
    root = ET.parse(PKG / "resources" / "icons" / "btfstudio.svg").getroot()
    assert root.tag.endswith("svg") and root.get("viewBox") == "0 0 256 256"


def test_pyinstaller_spec_refers_to_existing_files():
    spec = (REPO / "packaging" / "btfstudio.spec").read_text()
    tree = ast.parse(spec)
    called = {n.func.id for n in ast.walk(tree) if isinstance(n, ast.Call) and isinstance(n.func, ast.Name)}
    assert {"Analysis", "PYZ", "EXE", "COLLECT", "collect_submodules", "collect_data_files"} <= called
    launcher = REPO / "packaging" / "btfstudio_launcher.py"
    assert '"btfstudio_launcher.py"' in spec and launcher.exists()
    ast.parse(launcher.read_text())
    assert 'collect_submodules("btfstudio")' in spec   # plugins are found at run time
    # the package data the spec collects is declared as package data too
    pyproject = (REPO / "pyproject.toml").read_text()
    assert '"resources/**/*"' in pyproject and (PKG / "resources" / "icons" / "btfstudio.svg").exists()

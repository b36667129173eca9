# -*- mode: python ; coding: utf-8 -*-
"""PyInstaller spec of BTF Studio: one folder with the `btfstudio` executable (CLI and workstation).

Build from the repository root, in the project's venv with PyInstaller installed:

    pyinstaller packaging/btfstudio.spec --noconfirm

The result is dist/btfstudio/btfstudio. Subcommands, benchmarks, demo stages and GUI panels are
plugins found by module discovery at run time, so every btfstudio submodule is listed as a hidden
import; the package data (icons, rig presets, shaders) travels as data files.
"""
import os
from PyInstaller.utils.hooks import collect_data_files, collect_submodules

ROOT = os.path.abspath(os.path.join(SPECPATH, ".."))

hiddenimports = collect_submodules("btfstudio")
hiddenimports += collect_submodules("pyqtgraph")
hiddenimports += ["OpenEXR", "Imath", "serial", "serial.tools.list_ports", "skimage", "sklearn"]

datas = collect_data_files("btfstudio", includes=["resources/**/*", "shaders/**/*"])
datas += collect_data_files("pyqtgraph")

a = Analysis(
    [os.path.join(SPECPATH, "btfstudio_launcher.py")],
    pathex=[ROOT],
    binaries=[],
    datas=datas,
    hiddenimports=hiddenimports,
    hookspath=[],
    runtime_hooks=[],
    excludes=["tkinter", "pytest", "hypothesis", "IPython"],
    noarchive=False,
)
pyz = PYZ(a.pure)

exe = EXE(
    pyz,
    a.scripts,
    [],
    exclude_binaries=True,
    name="btfstudio",
    debug=False,
    strip=False,
    upx=False,
    console=True,   # the same executable serves the CLI; the window opens when run without arguments
)   # no icon= here: on Linux the desktop entry supplies it (packaging/btfstudio.desktop)

coll = COLLECT(
    exe,
    a.binaries,
    a.datas,
    strip=False,
    upx=False,
    name="btfstudio",
)

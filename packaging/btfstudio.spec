# -*- mode: python ; coding: utf-8 -*-
"""PyInstaller spec of BTF Studio: one folder with the `btfstudio` executable (CLI and workstation).

Build with one command from the repository root (installs PyInstaller, the optional dependency group
``bundle``, into the venv, builds, checks the bundle starts, writes the desktop entry beside it):

    ./bootstrap bundle

which runs ``pyinstaller packaging/btfstudio.spec --noconfirm --distpath dist --workpath build/pyinstaller``.
The result is dist/btfstudio/btfstudio. Subcommands, benchmarks, demo stages and GUI panels are
plugins found by module discovery at run time, so every btfstudio submodule is listed as a hidden
import; the package data (icons, rig presets, shaders) travels as data files.
"""
import os
from PyInstaller.utils.hooks import collect_data_files, collect_submodules

ROOT = os.path.abspath(os.path.join(SPECPATH, ".."))

hiddenimports = collect_submodules("btfstudio")
# pyqtgraph's examples open windows when imported (a headless build dies there) and its opengl and jupyter
# parts need packages the workstation does not use
hiddenimports += collect_submodules(
    "pyqtgraph", filter=lambda n: not n.startswith(("pyqtgraph.examples", "pyqtgraph.opengl", "pyqtgraph.jupyter")))
hiddenimports += ["OpenEXR", "Imath", "skimage", "sklearn"]
# pyserial opens socket:// (the simulated rig), loop:// and rfc2217:// URLs through handler modules it imports
# by name at run time ("serial.urlhandler.protocol_" + scheme): PyInstaller cannot see them, so list them all
hiddenimports += collect_submodules("serial")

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

import subprocess
import sys


def test_cli_names_the_integrators_of_core():
    from btfstudio.commands.rangemap import METHODS
    from btfstudio.core.rangemap.integrate import METHODS as CORE
    assert tuple(METHODS) == tuple(CORE)


def test_building_the_cli_imports_no_numba_or_qt():
    code = ("import sys, btfstudio.cli as c; c.build_parser(); "
            "print(sorted(m for m in ('numba', 'PySide6', 'scipy', 'cv2') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert "numba" not in out and "PySide6" not in out, out


def test_atomic_writes_get_the_usual_file_mode(tmp_path):
    import os
    from btfstudio.core import atomic
    atomic.write_text(tmp_path / "a.txt", "x")
    mask = os.umask(0)
    os.umask(mask)
    assert (tmp_path / "a.txt").stat().st_mode & 0o777 == 0o666 & ~mask

"""The desktop bundle: packaging/btfstudio.spec builds with PyInstaller, the bundle starts (``--version``) and runs
the whole quick demo with every stage passing (the capture stage needs pyserial's socket:// handler in the
bundle; the workstation stage starts the bundle itself, not ``python -m``).

Marked slow: the build takes a minute or more and about 760 MB. ``./bootstrap test`` installs PyInstaller (the
``bundle`` extra) and runs it; ``BTF_BUNDLE=dist/btfstudio/btfstudio`` tests an existing bundle instead (as built
by ``./bootstrap bundle``)."""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

import btfstudio

REPO = Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    given = os.environ.get("BTF_BUNDLE")
    if given:
        return Path(given).resolve(), None
    pyinstaller = shutil.which("pyinstaller") or str(Path(sys.executable).with_name("pyinstaller"))
    if not Path(pyinstaller).exists():
        pytest.skip("PyInstaller is not installed: pip install -e '.[bundle]' (./bootstrap test installs it)")
    d = tmp_path_factory.mktemp("bundle")
    env = dict(os.environ, PYTHONPATH=str(REPO), QT_QPA_PLATFORM="offscreen")
    t0 = time.perf_counter()
    proc = subprocess.run([pyinstaller, str(REPO / "packaging" / "btfstudio.spec"), "--noconfirm",
                           "--distpath", str(d / "dist"), "--workpath", str(d / "build")],
                          cwd=str(REPO), env=env, capture_output=True, text=True, timeout=3600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    exe = d / "dist" / "btfstudio" / "btfstudio"
    assert exe.exists()
    return exe, time.perf_counter() - t0


def test_bundle_starts(bundle):
    exe, seconds = bundle
    out = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == f"btfstudio {btfstudio.__version__}"
    size = sum(f.stat().st_size for f in exe.parent.rglob("*") if f.is_file())
    print(f"bundle {exe.parent}: {size / 2**20:.0f} MiB" + (f", built in {seconds:.0f} s" if seconds else ""))
    assert size > 50 * 2**20                          # Qt, numpy, scipy, OpenCV: a real bundle, not a stub


def test_bundle_runs_the_whole_quick_demo(bundle, tmp_path):
    exe, _ = bundle
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    env.pop("PYTHONPATH", None)                      # the bundle must not need the source tree
    proc = subprocess.run([str(exe), "demo", "--quick", "--out", str(tmp_path / "demo"), "--json"],
                          capture_output=True, text=True, timeout=3000, env=env, cwd=str(tmp_path))
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    assert lines, proc.stderr[-4000:]
    res = json.loads(lines[-1])
    assert res["failed"] == [], proc.stderr[-6000:]
    assert proc.returncode == 0
    titles = " ".join(res["sections"]).lower()
    assert "capture" in titles and "workstation" in titles
    assert (tmp_path / "demo" / "index.html").exists()

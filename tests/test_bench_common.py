"""The JSON vocabulary every bench shares (btfstudio/benches/_common.py): checked on the quickest benches and
on the helper itself. Keys only: benchmarks are never speed tests."""
import json
import subprocess
import sys

import pytest

from btfstudio.benches import _common


def test_measure_adds_the_shared_keys_and_keeps_the_stage_s():
    out = _common.measure(lambda a: {"seconds": 1.0, "baseline": "x", "speedup": 2.0}, None)
    assert _common.check_vocabulary(out) == []
    assert out["baseline"] == "x" and out["speedup"] == 2.0 and out["cpus"] >= 1
    bare = _common.measure(lambda a: {"seconds": 1.0}, None)
    assert bare["baseline"] is None and bare["speedup"] is None and _common.check_vocabulary(bare) == []
    assert _common.check_vocabulary({"seconds": 1}) == list(_common.SHARED_KEYS)


def test_speedup_divides_safely():
    assert _common.speedup(3.0, 1.5) == 2.0
    assert _common.speedup(1.0, 0.0) is None and _common.speedup(None, 1.0) is None
    assert _common.speedup(float("nan"), 1.0) is None


@pytest.mark.parametrize("argv", [
    ["photometric", "--size", "16", "--presets", "lambertian", "--analytic-size", "64", "--repeats", "1"],
    ["store", "--size", "8", "--directions", "rings:0/1,45/2", "--repeats", "1"],
])
def test_bench_json_has_the_shared_vocabulary(argv):
    r = subprocess.run([sys.executable, "-m", "btfstudio.cli", "bench", *argv, "--json"], capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert _common.check_vocabulary(out) == [], out
    assert isinstance(out["baseline"], str) and out["speedup"] > 0

"""``btfstudio bench batch --quick``: the bench's parts run and report what they measured (no speed is
checked here: benches are never unit tests)."""
import json
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]


def test_bench_batch_quick_identity_and_costs(tmp_path):
    import os
    env = dict(os.environ, PYTHONPATH=str(REPO))
    out = subprocess.run([sys.executable, "-m", "btfstudio", "bench", "batch", "--quick", "--parts", "identity,costs",
                          "--probe-views", "1", "--dir", str(tmp_path), "--json"],
                         capture_output=True, text=True, env=env, timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["identical"] is True and r["identity_compare"]["files"] > 50
    for k in ("speedup_2_workers", "seconds_1_worker", "seconds_2_workers", "load_average_at_start", "baseline"):
        assert k in r
    assert r["two_workers"]["workers"] == 2 and r["one_worker"]["threads_per_task"] == 1
    costs = r["per_task_costs"]
    assert {"simulate_view", "segment_block", "segment_cluster", "fit_view_task", "fit_save"} <= set(costs)
    assert costs["simulate_view"]["count"] == 2 * 5 and costs["fit_view_task"]["bytes_read_mean"] == 25 * 32 * 32 * 12 // 5
    assert set(r["fit_probes"]) == {"plm", "plmc"}
    rows = r["capacity"]["rows"]
    assert rows and all(x["hours"] > 0 for x in rows)
    # more workers, fewer hours
    h = {(x["materials"], x["size"], x["workers"]): x["hours"] for x in rows}
    assert h[(10, 800, 16)] < h[(10, 800, 2)] and h[(50, 800, 16)] > h[(10, 800, 16)]
    assert list(tmp_path.iterdir()) == []        # the scratch folder is removed

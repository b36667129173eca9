"""Batch processing: identity in process vs on workers, resume counts, a killed worker, a killed client,
a corrupt source (tiny virtual materials; one local 2-worker cluster shared by the module)."""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from btfstudio.batch import plan_from_dict, run_plan, task_runs
from btfstudio.batch.digest import compare, products_digest
from btfstudio.batch.runner import BatchRun
from btfstudio.core.errors import InputError

REPO = Path(__file__).resolve().parents[1]
DIRS = "rings:0/1,45/4"          # 5 directions: 25 images per material


def _plan(workdir, sources=None, stages=None):
    sources = sources or [{"name": "leather", "virtual": "leather", "size": 32, "directions": DIRS},
                          {"name": "wood", "virtual": "wood", "size": 32, "directions": DIRS, "seed": 2}]
    stages = stages or {"segment": {"clusters": 3}, "lm": {"max_iter": 8, "init_sample": 256},
                        "mrf": {"n_levels": 2, "range_tile": 16, "orders": [1, 2]},
                        "render": {"models": ["lm", "mrf"], "frames": [[0, 0, 45, 90], [45, 90, 45, 270]]}}
    return plan_from_dict({"workdir": str(workdir), "sources": sources, "stages": stages})


@pytest.fixture(scope="module")
def client():
    distributed = pytest.importorskip("distributed")
    cluster = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None,
                                       silence_logs=50)
    c = distributed.Client(cluster)
    yield c
    c.close()
    cluster.close()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The in-process run every other run is compared with."""
    wd = tmp_path_factory.mktemp("inproc")
    report = run_plan(_plan(wd))
    return report, products_digest(report)


def test_plan_checks_name_the_fault(tmp_path):
    with pytest.raises(InputError, match="virtual material among"):
        _plan(tmp_path, sources=[{"virtual": "marble"}])
    with pytest.raises(InputError, match=r"\[stages.segment\].*options among"):
        _plan(tmp_path, stages={"segment": {"clusterz": 3}})
    with pytest.raises(InputError, match="fit option"):
        _plan(tmp_path, stages={"plm": {"refin": 3}})
    with pytest.raises(InputError, match="model stages that the plan runs"):
        _plan(tmp_path, stages={"render": {"models": ["plm"]}})
    with pytest.raises(InputError, match="a name used by no other source"):
        _plan(tmp_path, sources=[{"virtual": "wood"}, {"virtual": "wood"}])
    from btfstudio.batch import load_plan
    bad = tmp_path / "p.toml"
    bad.write_text("[[sources]\nvirtual = 'wood'\n")
    with pytest.raises(InputError, match="p.toml: expected a batch plan in TOML"):
        load_plan(bad)


def test_in_process_run_is_complete_and_a_rerun_runs_nothing(reference, tmp_path):
    report, digest = reference
    assert report["ok"], report
    for m in ("leather", "wood"):
        st = report["materials"][m]["stages"]
        assert st["source"]["tasks"] == 5 + 2 and st["segment"]["tasks"] == 5 + 2 and st["lm"]["tasks"] == 5 + 1
        assert st["render"]["tasks"] == 4 and all(v["state"] == "done" for v in st.values())
        assert any(k.endswith("model-car2d/001/params.npy") for k in digest[m])
        assert any(k.startswith("renders/mrf/frame-001.png") for k in digest[m])
    runs = task_runs(report["workdir"])
    assert runs["finished_twice"] == [] and runs["completions"] == report["tasks"]["ran"] == report["tasks"]["tasks"]
    again = run_plan(_plan(report["workdir"]))
    assert again["tasks"]["ran"] == 0 and again["tasks"]["done_before"] == report["tasks"]["tasks"]
    assert task_runs(report["workdir"])["finished_twice"] == []
    assert compare(digest, products_digest(again))["identical"]


def test_batch_products_equal_the_plain_core_functions(reference, tmp_path):
    """The simulated images are simulate_dataset's, the LM model fit_model's, byte for byte."""
    from btfstudio.core.geometry import sampling
    from btfstudio.core.materials import simulate_dataset
    from btfstudio.core.models.reflectance.fitting import fit_model
    from btfstudio.core.store import open_dataset
    report, _ = reference
    ds_batch = Path(report["materials"]["wood"]["dataset"])
    s = sampling(DIRS)
    simulate_dataset("wood", 32, s, s, tmp_path / "wood.btfd", seed=2).close()
    assert (tmp_path / "wood.btfd" / "images.raw").read_bytes() == (ds_batch / "images.raw").read_bytes()
    with open_dataset(tmp_path / "wood.btfd", "a") as ds:
        r = fit_model(ds, "lm", max_iter=8, init_sample=256)
    assert (Path(r["path"]) / "params.npy").read_bytes() == (ds_batch / "derived/model-lm/001/params.npy").read_bytes()


def test_local_workers_give_identical_products(reference, client, tmp_path):
    _, digest = reference
    run = BatchRun(_plan(tmp_path), client=client)
    report = run.run()
    assert report["ok"] and report["tasks"]["ran"] == report["tasks"]["tasks"]
    assert len({c["pid"] for c in run.costs} - {os.getpid()}) == 2      # both workers worked
    cmp = compare(digest, products_digest(report))
    assert cmp["identical"], cmp
    assert cmp["files"] > 100
    # the comparison can fail: one byte changed in one image
    raw = Path(report["materials"]["leather"]["dataset"]) / "images.raw"
    b = bytearray(raw.read_bytes())
    b[100] ^= 1
    raw.write_bytes(bytes(b))
    assert compare(digest, products_digest(report))["different"] == ["leather/dataset/images.raw"]


def test_a_worker_killed_mid_task_changes_nothing(reference, client, tmp_path):
    from btfstudio.batch.faults import WorkerKiller
    _, digest = reference
    run = BatchRun(_plan(tmp_path), client=client)
    killer = WorkerKiller(run, delay_s=0.5)
    killer.start()
    report = run.run()
    killer.stop()
    killer.join()
    assert killer.killed is not None, "the run ended before a worker could be killed in mid-task"
    assert report["ok"], report
    assert compare(digest, products_digest(report))["identical"]
    events = [e for e in __import__("btfstudio.batch.tasks", fromlist=["x"]).read_journal(tmp_path)
              if e["task"] == killer.killed["task"]]
    starts = [e for e in events if e["event"] == "start"]
    dones = [e for e in events if e["event"] == "done"]
    # started on the killed worker, never finished there, finished once on another process
    assert killer.killed["pid"] in [e["pid"] for e in starts]
    assert len(dones) == 1 and dones[0]["pid"] != killer.killed["pid"]
    assert task_runs(tmp_path)["finished_twice"] == []


def test_a_corrupt_source_fails_alone_with_its_name(client, tmp_path):
    from btfstudio.core.geometry import sampling
    from btfstudio.core.store import create_dataset
    bad = tmp_path / "broken.btfd"
    s = sampling(DIRS)
    with create_dataset(bad, s, s, 8, 8) as ds:
        for v in range(len(s)):
            ds.write_reflectance_field(v, np.ones((len(s), 8, 8, 3), np.float32))
    os.truncate(bad / "images.raw", 1000)
    sources = [{"name": "wool", "virtual": "wool", "size": 16, "directions": DIRS},
               {"name": "broken", "dataset": str(bad)},
               {"name": "foil", "virtual": "foil", "size": 16, "directions": DIRS}]
    for sched in (None, "client"):
        wd = tmp_path / f"run-{sched}"
        plan = _plan(wd, sources=sources, stages={"segment": {"clusters": 2}})
        report = BatchRun(plan, client=client if sched else None).run()
        assert not report["ok"]
        m = report["materials"]
        assert m["wool"]["ok"] and m["foil"]["ok"]
        assert m["broken"]["stages"]["source"]["state"] == "failed"
        assert m["broken"]["stages"]["segment"]["state"] == "blocked"
        err = m["broken"]["error"]
        assert "DatasetError" in err and str(bad / "images.raw") in err and "found 1000 bytes" in err


def _journal_done(workdir) -> int:
    from btfstudio.batch.tasks import read_journal
    return sum(e["event"] == "done" for e in read_journal(workdir))


def test_client_killed_and_rerun_runs_no_finished_task_twice(tmp_path):
    """The CLI (in process) is SIGKILLed after some tasks; the rerun completes, and the journal shows
    every task finished exactly once."""
    plan = tmp_path / "plan.toml"
    plan.write_text(f"""
workdir = "work"
[[sources]]
name = "leather"
virtual = "leather"
size = 32
directions = "{DIRS}"
[[sources]]
name = "fabric"
virtual = "fabric"
size = 32
directions = "{DIRS}"
[stages.segment]
clusters = 3
[stages.lm]
max_iter = 8
init_sample = 256
""")
    env = dict(os.environ, PYTHONPATH=str(REPO))
    cmd = [sys.executable, "-m", "btfstudio", "batch", str(plan), "--json"]
    p = subprocess.Popen(cmd, cwd=tmp_path, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    t0 = time.monotonic()
    while _journal_done(tmp_path / "work") < 12 and time.monotonic() - t0 < 120 and p.poll() is None:
        time.sleep(0.02)
    assert p.poll() is None, "the run ended before it could be killed"
    p.send_signal(signal.SIGKILL)
    p.wait()
    done_before = _journal_done(tmp_path / "work")
    assert done_before >= 12
    out = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    report = json.loads(out.stdout.strip().splitlines()[-1])
    assert report["ok"]
    runs = report["journal"]
    assert runs["finished_twice"] == []
    assert runs["completions"] == report["tasks"]["tasks"]            # every task finished exactly once
    assert report["tasks"]["done_before"] >= done_before
    assert report["tasks"]["ran"] == report["tasks"]["tasks"] - report["tasks"]["done_before"]


def test_batch_rectification_by_frame_ranges_equals_rectify_session(tmp_path):
    """A marker-less session without homography hints (orientation from the first good frame, which
    one task finds and every frame-range task uses), one black frame: frames_per_task = 3 gives the
    dataset, state and rectification product of rectify_session, byte for byte."""
    import cv2
    import tifffile
    from btfstudio.core.rectify.batch import rectify_session
    from btfstudio.core.rectify.frame import RectifyParams
    from btfstudio.core.rectify.sim import read_journal, write_session
    rng = np.random.default_rng(8)
    samp = cv2.GaussianBlur(rng.uniform(0.05, 0.6, (96, 96)).astype(np.float32), (0, 0), 2.5)
    sess = write_session(tmp_path / "s", [(0, 0), (30, 100), (45, 200), (60, 300)], lights_deg=[(0, 0), (30, 90)],
                         sample_image=np.repeat(samp[..., None], 3, 2), markers=False, width=640, height=480,
                         focal_px=1340.0, px_per_mm=6.0, seed=3)
    recs = read_journal(sess)
    for r in recs:
        r.pop("nominal_homography")
    (sess / "journal.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    tifffile.imwrite(str(sess / recs[0]["file"]), np.zeros((480, 640, 3), np.uint16), photometric="rgb")
    ref = tmp_path / "ref.btfd"
    res = rectify_session(sess, ref, params=RectifyParams(size=48))
    assert res["written"] == 7 and len(res["flagged"]) == 1     # frame 0 black: the reference is frame 1
    plan = plan_from_dict({"workdir": str(tmp_path / "work"), "options": {"frames_per_task": 3},
                           "sources": [{"name": "s", "session": str(sess), "out": str(tmp_path / "b.btfd")}],
                           "stages": {"rectify": {"size": 48}}})
    report = run_plan(plan)
    assert report["ok"], report
    assert report["materials"]["s"]["stages"]["source"]["tasks"] == 1 + 3 + 1
    b = tmp_path / "b.btfd"
    for f in ("images.raw", "written.npy", "rectify_reference.npy"):
        assert (b / f).read_bytes() == (ref / f).read_bytes(), f
    for a in ("homography", "flags", "residual_rmse_px", "registration_estimate_px"):
        assert (b / f"derived/rectification/001/{a}.npy").read_bytes() == \
            (ref / f"derived/rectification/001/{a}.npy").read_bytes(), a
    sb, sr = (json.loads((d / "rectify_state.json").read_text()) for d in (b, ref))
    for e in sr["frames"].values():
        e.get("stats", {}).pop("seconds", None)       # the only difference: the batch's times are in its journal
    assert json.dumps(sb, sort_keys=True) == json.dumps(sr, sort_keys=True)
    # the classic command continues the batch's dataset: nothing left to do
    again = rectify_session(sess, b, params=RectifyParams(size=48))
    assert again["processed"] == 0 and again["skipped"] == 8


def test_fit_and_segment_commands_with_a_scheduler(reference, capsys):
    """``btfstudio fit lm DS --scheduler local:1`` and ``segment DS --scheduler local:1`` store the same
    arrays as without the flag, and leave no work folder behind."""
    import shutil
    from btfstudio.cli import main
    report, _ = reference
    src = Path(report["materials"]["leather"]["dataset"])
    ds = src.parent / "copy.btfd"
    shutil.copytree(src, ds)
    assert main(["fit", "lm", str(ds), "--max-iter", "8", "--init-sample", "256", "--quiet", "--json"]) == 0
    assert main(["fit", "lm", str(ds), "--max-iter", "8", "--init-sample", "256", "--scheduler", "local:1",
                 "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["scheduler"] == "local:1" and out["tasks"]["ran"] == out["tasks"]["tasks"] == 1 + 5 + 1
    a, b = (ds / "derived/model-lm" / v / "params.npy" for v in ("002", "003"))
    assert a.read_bytes() == b.read_bytes()
    assert main(["segment", str(ds), "--clusters", "3", "--json"]) == 0
    assert main(["segment", str(ds), "--clusters", "3", "--scheduler", "local:1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["clusters"] == 3 and out["version"] == 3
    for arr in ("index", "features", "centres"):
        assert (ds / f"derived/segmentation/002/{arr}.npy").read_bytes() == \
            (ds / f"derived/segmentation/003/{arr}.npy").read_bytes()
    assert not [p for p in (ds / "derived").iterdir() if p.name.startswith(".batch")]

"""Demo stage: the workstation itself, opened on the material dataset and photographed headless.

Runs ``btfstudio gui DATASET --screenshot PNG`` in a child process with Qt's offscreen platform
(no display needed, and the demo process never loads Qt): the main window discovers its panels (the
Data panel alone with ``ctx.quick``), the
Data panel opens the dataset, shows one (view, light) image and the ABRDF of the centre pixel (the
view × light image of thesis fig. 2.4, read in a background job), and the window is saved as PNG.
"""
from __future__ import annotations

TITLE = "Workstation: main window, Data panel, background jobs (offscreen screenshot)"
REQUIRES = ("dataset",)


def run(ctx, section):
    import json
    import os
    import subprocess
    import sys

    png = ctx.work / "workstation.png"
    cmd = [sys.executable, "-m", "btfstudio", "gui", str(ctx.state["dataset"]), "--screenshot", str(png),
           "--platform", "offscreen", "--window-size", "1400x900", "--json"] + (["--data-only"] if ctx.quick else [])
    env = dict(os.environ, QT_QPA_PLATFORM="offscreen")
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=180, env=env)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("{")]
    if proc.returncode != 0 or not lines:
        raise RuntimeError(f"`{' '.join(cmd)}` failed (exit {proc.returncode}):\n{proc.stderr[-3000:]}")
    res = json.loads(lines[-1])
    section.text(f"The main window lists {len(res['panels'])} workflow panels ({', '.join(res['panels'])}). "
                 f"The Data panel shows view {res['view']} and light {res['light']} of the material dataset "
                 f"and the ABRDF of pixel {tuple(res['pixel'])} as a {res['abrdf_shape'][1]} views × "
                 f"{res['abrdf_shape'][0]} lights image (columns = views, rows = lights, lines between θ "
                 f"rings), read in a background job. Reproduce with: "
                 f"btfstudio gui DATASET --screenshot window.png")
    section.image("main-window", png, "BTF Studio main window (Qt offscreen platform)")
    section.figure("panels", len(res["panels"]))
    section.figure("screenshot_seconds", res["seconds"])
    ctx.state["workstation_png"] = str(png)

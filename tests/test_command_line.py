"""The command line's one vocabulary (btfstudio/commands/_options.py): --view/--light are θ,φ directions,
--views/--lights index lists, --size N the image side, --quiet on every long command, --json never draws a
progress bar; and `btfstudio synth --out a.exr` writes an OpenEXR file equal to the .npy output."""
from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from btfstudio.cli import build_parser, main

LONG_COMMANDS = ("capture", "demo", "export", "fit", "import", "rangemap", "rectify", "segment", "simulate")


def _commands():
    """(name, parser) of every command and sub-command (fit KIND, bench STAGE)."""
    p = build_parser()
    sub = next(a for a in p._actions if isinstance(a, argparse._SubParsersAction))
    for name, sp in sub.choices.items():
        nested = [a for a in sp._actions if isinstance(a, argparse._SubParsersAction)]
        if nested:
            for k, kp in nested[0].choices.items():
                yield f"{name} {k}", kp
        else:
            yield name, sp


def _flags(parser):
    return {s: a for a in parser._actions for s in a.option_strings}


def test_every_long_command_has_quiet_and_json():
    seen = set()
    for name, p in _commands():
        if name.split()[0] in LONG_COMMANDS:
            f = _flags(p)
            assert "--quiet" in f and "--json" in f, name
            seen.add(name.split()[0])
    assert seen == set(LONG_COMMANDS)


def test_one_meaning_per_flag():
    for name, p in _commands():
        f = _flags(p)
        for flag in ("--view", "--light"):
            if flag in f:
                assert "θ,φ" in (f[flag].metavar or "") + (f[flag].help or ""), f"{name} {flag}"
        for flag in ("--views", "--lights"):
            if flag in f:
                assert "indices" in (f[flag].help or ""), f"{name} {flag}: a list of indices"
        if "--size" in f:
            a = f["--size"]
            assert a.metavar != "WxH" and "window" not in (a.help or ""), f"{name} --size: the image side"
            assert a.type in (None, int) and (a.type or str)("64"), f"{name} --size N"


def test_angles_and_indices_readers():
    from btfstudio.commands import _options as O
    from btfstudio.core.errors import InputError
    assert O.angles("30,90") == (30.0, 90.0) and O.indices("0,3,5-7") == [0, 3, 5, 6, 7]
    for bad in ("30", "a,b", "1,2,3"):
        with pytest.raises(InputError, match="--view"):
            O.angles(bad)
    with pytest.raises(InputError, match="--views"):
        O.indices("1,x")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    """A 16² leather dataset: 2 views × the sparse lights, with an LM model of view 0."""
    from btfstudio.core.geometry import Sampling, sparse
    from btfstudio.core.materials import simulate_dataset
    path = tmp_path_factory.mktemp("cli") / "tiny.btfd"
    simulate_dataset("leather", 16, Sampling.from_rings("v", ((0, 1), (45, 1))), sparse(), path, seed=0).close()
    assert main(["fit", "lm", str(path), "--views", "0", "--max-iter", "10", "--quiet"]) == 0
    return path


@pytest.mark.parametrize("argv", [
    ["segment", "{ds}", "--dry-run", "--clusters", "2"],
    ["rangemap", "{ds}", "--no-save"],
    ["fit", "lm", "{ds}", "--views", "1", "--max-iter", "5", "--no-resume"],
    ["export", "{ds}", "--format", "utia", "--out", "{tmp}/u"],
    ["simulate", "--preset", "wool", "--size", "8", "--directions", "rings:0/1", "--out", "{tmp}/s.btfd"],
], ids=lambda a: a[0])
def test_json_draws_no_progress_bar(argv, tiny, tmp_path, capsys):
    args = [a.format(ds=tiny, tmp=tmp_path) for a in argv]
    assert main(args + ["--json"]) == 0
    out, err = capsys.readouterr()
    json.loads(out.strip().splitlines()[-1])
    assert "ETA" not in out and "\r" not in out and "ETA" not in err, (out[-300:], err[-300:])


def test_without_json_the_bar_is_on_stderr_and_quiet_silences_it(tiny, tmp_path, capsys):
    argv = ["simulate", "--preset", "wool", "--size", "8", "--directions", "rings:0/1", "--out"]
    assert main(argv + [str(tmp_path / "a.btfd")]) == 0
    out, err = capsys.readouterr()
    assert "ETA" in err and "ETA" not in out
    assert main(argv + [str(tmp_path / "b.btfd"), "--quiet"]) == 0
    assert "ETA" not in capsys.readouterr().err


def test_synth_exr_reads_back_equal_to_npy(tiny, tmp_path, capsys):
    import OpenEXR
    base = ["synth", str(tiny), "--kind", "lm", "--view", "0,0", "--light", "30,60", "--size", "24"]
    assert main(base + ["--out", str(tmp_path / "a.npy")]) == 0
    assert main(base + ["--out", str(tmp_path / "a.exr"), "--json"]) == 0
    res = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert res["out"].endswith("a.exr") and (res["height"], res["width"]) == (24, 24)
    ref = np.load(tmp_path / "a.npy")
    raw = (tmp_path / "a.exr").read_bytes()
    assert raw[:4] == b"\x76\x2f\x31\x01"            # the OpenEXR magic number, not .npy bytes
    with OpenEXR.File(str(tmp_path / "a.exr")) as f:
        got = np.asarray(f.channels()["RGB"].pixels)
    assert got.dtype == np.float32 and got.shape == ref.shape == (24, 24, 3)
    np.testing.assert_array_equal(got, ref)
    assert float(ref.max()) > 0

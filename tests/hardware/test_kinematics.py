"""Kinematics: positions <-> angles round trips, reachability errors, rig TOML files."""
import numpy as np
import pytest

from btfstudio.core.errors import InputError
from btfstudio.core.geometry import angular_distance, bonn81, sph_to_vec_deg
from btfstudio.hardware.kinematics import Unreachable, builtin_rigs, load_rig


def _round_trip_error(rig, tl, pl, tv, pv):
    pos = rig.positions(tl, pl, tv, pv)
    a = rig.angles(pos)
    e1 = angular_distance(sph_to_vec_deg(a[0], a[1]), sph_to_vec_deg(tl, pl))
    e2 = angular_distance(sph_to_vec_deg(a[2], a[3]), sph_to_vec_deg(tv, pv))
    return max(float(e1), float(e2)), pos


def test_bonn_round_trip_every_bonn81_pair():
    rig = load_rig("bonn")
    s = bonn81()
    req, got = [], []
    for v in range(len(s)):
        for l in range(len(s)):
            a = (s.theta_deg[l], s.phi_deg[l], s.theta_deg[v], s.phi_deg[v])
            pos = rig.positions(*a)
            for dev, axes in pos.items():
                for ax, x in axes.items():
                    lo, hi = rig.devices[dev][ax][:2]
                    assert lo - 1e-9 <= x <= hi + 1e-9
            req.append(a)
            got.append(rig.angles(pos))
    req, got = np.array(req), np.array(got)
    assert len(req) == 6561
    e_l = angular_distance(sph_to_vec_deg(got[:, 0], got[:, 1]), sph_to_vec_deg(req[:, 0], req[:, 1]))
    e_v = angular_distance(sph_to_vec_deg(got[:, 2], got[:, 3]), sph_to_vec_deg(req[:, 2], req[:, 3]))
    assert max(e_l.max(), e_v.max()) < 1e-9


def test_positions_are_physical_for_head_on():
    rig = load_rig("bonn")
    pos = rig.positions(0, 0, 0, 0)        # light and camera both along the normal: rail at 0
    assert abs(pos["rail"]["angle"]) < 1e-9
    pos = rig.positions(30, 0, 0, 0)       # 30° between light and view: the rail turns 30°
    assert abs(pos["rail"]["angle"] - 30.0) < 1e-9
    pose = rig.pose(pos)
    assert np.allclose(pose.R[:, 2], pose.view)   # the sample faces the camera head-on


def test_unreachable_requests_raise():
    bonn, curet, yale = load_rig("bonn"), load_rig("curet"), load_rig("yale")
    with pytest.raises(Unreachable, match="θl within"):
        bonn.positions(95, 0, 0, 0)
    with pytest.raises(Unreachable, match="θv within"):
        bonn.positions(0, 0, -1, 0)
    with pytest.raises(Unreachable, match="camera stops"):
        curet.positions(30, 0, 0, 0)          # 30° is none of the 7 CUReT camera stops
    with pytest.raises(Unreachable, match="at least 10°"):
        curet.positions(20, 0, 20, 0)         # the camera would shadow the sample
    with pytest.raises(Unreachable, match="from the camera"):
        yale.positions(45, 90, 45, 90)        # the lamp arm cannot sit on the camera
    tight = dict(bonn.config)
    tight["camera"] = dict(tight["camera"], limits=[0.0, 90.0])
    with pytest.raises(Unreachable, match="rail angle within"):
        load_rig(tight).positions(75, 0, 75, 180)   # 150° apart: beyond a 90° rail


def test_curet_and_yale_round_trips():
    curet, yale = load_rig("curet"), load_rig("yale")
    rng = np.random.default_rng(1)
    n = 0
    for _ in range(300):
        tl, tv = rng.uniform(0, 80, 2)
        pl, pv = rng.uniform(0, 360, 2)
        try:
            err, _ = _round_trip_error(yale, tl, pl, tv, pv)
        except Unreachable:
            continue
        assert err < 1e-9
        n += 1
    assert n > 250
    # CUReT: pairs made at a camera stop
    for stop in curet.stops[:5]:
        v = sph_to_vec_deg(20.0, 40.0)
        # rotate v about an axis perpendicular to it by the stop angle, keeping it on the hemisphere
        ax = np.cross(v, [0, 0, 1.0]); ax /= np.linalg.norm(ax)
        c, s = np.cos(np.radians(stop)), np.sin(np.radians(stop))
        l = v * c + np.cross(ax, v) * s
        if l[2] <= 0.05:
            l = v * c - np.cross(ax, v) * s
        if l[2] <= 0.05:
            continue
        tl, pl = np.degrees(np.arccos(l[2])), np.degrees(np.arctan2(l[1], l[0])) % 360
        err, pos = _round_trip_error(curet, tl, pl, 20.0, 40.0)
        assert err < 1e-9 and pos["rail"]["angle"] in curet.stops


def test_rig_files(tmp_path):
    assert {"bonn", "curet", "yale"} <= set(builtin_rigs())
    bonn = load_rig("bonn")
    p = tmp_path / "my.toml"
    p.write_text(bonn.to_toml_text())
    again = load_rig(str(p))
    assert again.config == bonn.config
    assert again.positions(30, 60, 45, 200) == bonn.positions(30, 60, 45, 200)
    bad = tmp_path / "bad.toml"
    bad.write_text("name = 'x'\n[light]\nmode = 'laser'\n")
    with pytest.raises(InputError, match="bad.toml"):
        load_rig(str(bad))
    bad.write_text("name = [\n")
    with pytest.raises(InputError, match="valid TOML"):
        load_rig(str(bad))
    with pytest.raises(InputError, match="no such file"):
        load_rig(str(tmp_path / "missing.toml"))

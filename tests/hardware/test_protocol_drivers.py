"""Protocol framing and exact byte dialogues of each driver (after PyMeasure's expected_protocol)."""
from functools import reduce

import pytest

from btfstudio.core.errors import DeviceError
from btfstudio.hardware.drivers import Camera, DeviceRefused, Lamp, MotionController
from btfstudio.hardware.protocol import ProtocolError, checksum, decode_json, frame, parse_line
from btfstudio.hardware.testing import expected_protocol

SHA = "e47fb05e4bcddba3fe3d3c1a050f9ec9f1aea0564ca5fd5eb1df13ec2eeffadc"  # sha256(b"DNGBYTES")


def test_checksum_is_nmea_xor():
    body = b"#5 MOVE yaw=12.5 tilt=-30"
    assert checksum(body) == f"{reduce(lambda a, b: a ^ b, body):02X}" == "7B"
    assert frame(5, "MOVE", yaw=12.5, tilt=-30.0) == body + b"*7B\n"


def test_parse_fields_args_and_errors():
    m = parse_line(b"#7 ERR LIMIT yaw 200 -180 180*74\n")
    assert (m.tag, m.word, m.error_code, m.args) == (7, "ERR", "LIMIT", ["LIMIT", "yaw", "200", "-180", "180"])
    m = parse_line(b"#6 POS yaw=12.5 tilt=-30 spin=0*0C")
    assert m.fields == {"yaw": "12.5", "tilt": "-30", "spin": "0"} and m.float("yaw") == 12.5
    for bad in (b"#6 POS yaw=12.5 tilt=-30 spin=0*0D\n", b"POS yaw=1*00\n", b"#x POS*00\n", b"#6 POS\n",
                b"#6 P\xffS*00\n"):
        with pytest.raises(ProtocolError):
            parse_line(bad)


def test_motion_controller_dialogue():
    with expected_protocol(MotionController, [
        (b"#1 *IDN?*64\n", b"#1 IDN model=GMC-3 serial=0001 fw=1.0 axes=yaw,tilt,spin*17\n"),
        (b"#2 HOME*3E\n", b"#2 OK t=4.5*73\n"),
        (b"#3 STAT?*1D\n", b"#3 STAT state=HOMING homed=0*04\n"),
        (b"#4 STAT?*1A\n", b"#4 STAT state=IDLE homed=1*0C\n"),
        (b"#5 MOVE yaw=12.5 tilt=-30*7B\n", b"#5 OK t=1.5*71\n"),
        (b"#6 POS?*46\n", b"#6 POS yaw=12.5 tilt=-30 spin=0*0C\n"),
        (b"#7 MOVE yaw=200*65\n", b"#7 ERR LIMIT yaw 200 -180 180*74\n"),
        (b"#8 LIM?*4C\n", b"#8 LIM yaw=-180:180 tilt=-89:89*19\n"),
        (b"#9 STAT?*17\n", b"#9 STAT state=STALLED homed=0*43\n"),
    ]) as m:
        assert m.axes() == ["yaw", "tilt", "spin"]
        assert m.home() == 4.5
        assert m.wait_idle(timeout=5, poll=0)["homed"] == "1"
        assert m.move(yaw=12.5, tilt=-30) == 1.5
        assert m.position() == {"yaw": 12.5, "tilt": -30.0, "spin": 0.0}
        with pytest.raises(DeviceRefused) as ei:
            m.move(yaw=200)
        assert ei.value.code == "LIMIT" and "yaw 200 -180 180" in str(ei.value)
        assert m.limits() == {"yaw": (-180.0, 180.0), "tilt": (-89.0, 89.0)}
        with pytest.raises(DeviceError, match="stalled"):
            m.wait_idle(timeout=5, poll=0)


def test_lamp_dialogue():
    with expected_protocol(Lamp, [
        (b"#1 ON*33\n", b"#1 OK t=90*56\n"),
        (b"#2 STAT?*1C\n", b"#2 STAT state=WARMING level=0.7*42\n"),
        (b"#3 STAT?*1D\n", b"#3 STAT state=READY level=1*59\n"),
    ]) as lamp:
        assert lamp.on() == 90.0
        assert lamp.wait_ready(timeout=5, poll=0)["level"] == "1"


def test_camera_dialogue_with_binary_payload():
    with expected_protocol(Camera, [
        (b"#1 EXP s=0.25*08\n", b"#1 OK*36\n"),
        (b"#2 TRIG id=7*1E\n", b"#2 OK t=5.25*40\n"),
        (b"#3 DATA? id=7*38\n", b"#3 DATA id=7 n=8 sha256=" + SHA.encode() + b"*4D\nDNGBYTES"),
        (b"#4 META? id=7*32\n", b"#4 META id=7 b64=eyJ0aGV0YV9sIjozMH0=*2D\n"),
    ]) as cam:
        cam.set_exposure(0.25)
        assert cam.trigger(7) == 5.25
        assert cam.data(7) == b"DNGBYTES"
        assert cam.meta(7) == {"theta_l": 30}
    assert decode_json("eyJ0aGV0YV9sIjozMH0=") == {"theta_l": 30}


def test_retry_after_lost_garbled_and_stale_replies():
    with expected_protocol(MotionController, [
        (b"#1 MOVE yaw=12.5 tilt=-30*7F\n", None),                        # reply lost: time-out
        (b"#2 MOVE yaw=12.5 tilt=-30*7C\n", b"#2 OK t=1.6*70\n"[:-4] + b"*00\n"),  # garbled: bad checksum
        (b"#3 MOVE yaw=12.5 tilt=-30*7D\n", b"#1 OK t=1*6E\n#3 OK t=1.5*77\n"),    # stale #1 first, then #3
    ]) as m:
        assert m.move(yaw=12.5, tilt=-30) == 1.5
        assert m.stats["timeouts"] == 1 and m.stats["garbled"] == 1 and m.stats["stale"] == 1
        assert m.stats["retries"] == 2


def test_device_reported_checksum_error_is_retried_and_unknown_refused():
    with expected_protocol(Lamp, [
        (b"#1 ON*33\n", b"#0 ERR CHECKSUM*5B\n"),
        (b"#2 ON*30\n", b"#2 OK t=1*6D\n"),
        (b"#3 FOO*76\n", b"#3 ERR UNKNOWN FOO*7B\n"),
    ]) as lamp:
        assert lamp.on() == 1.0
        with pytest.raises(DeviceRefused) as ei:
            lamp.ask("FOO")
        assert ei.value.code == "UNKNOWN"


def test_gives_up_with_a_clear_error():
    with expected_protocol(Lamp, [(b"#1 ON*33\n", None), (b"#2 ON*30\n", None)], retries=1) as lamp:
        with pytest.raises(DeviceError) as ei:
            lamp.on()
    msg = str(ei.value)
    assert msg.startswith("Lamp: expected a valid reply to 'ON' within 2 tries") and "no reply" in msg

"""The sans-I/O URBI session against real URBI 1.0 bytes: banner, tags, streams, faults, and the
command bytes it builds (checked with the project's URBI script parser)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aibo_driver.errors import CorruptFrame, InvalidCommand, ProtocolVersionError
from aibo_driver.safety import clamp_joints
from aibo_driver.types import CameraFrame, SensorFrame
from aibo_driver.urbi import session as us
from aibo_driver.urbi.session import (
    SENSOR_ORDER,
    AudioData,
    BannerDone,
    Battery,
    Exposed,
    Fault,
    Reply,
    RobotErrorEvent,
    Unsolicited,
    UrbiSession,
)
from protocols import ers7
from protocols.urbi.script import ScriptError, parse_script

# The banner as URBI.BIN 1.0 rev 153 prints it (aibo-remote-interfaces.md §1.1).
BANNER = (
    b"[00139464:start] **************************************************************\n"
    b"[00139464:start] *** URBI Language specif 1.0 - Copyright (C) 2006  Gostai SAS\n"
    b"[00139464:start] *** URBI Kernel version 1.0 rev. 153 \n"
    b"[00139464:start] ***   URBI Engine 1.0 for Aibo ERS2xx/ERS7 Robots\n"
    b"[00139464:start] ***   (C) 2004-2006 Gostai SAS\n"
    b"[00139464:start] **************************************************************\n"
    b"[00139464:ident] *** ID: U597766392\n"
)
BATTERY = b"[00139470:power] *** Battery at 87.000000 %\n"


def wire_sensor_values():
    """Plausible wire values (degrees, cm, m/s^2) for every device of a sensor frame."""
    values = []
    for name in SENSOR_ORDER:
        dev = ers7.device(name)
        lo, hi = getattr(dev, "range_deg", None) or dev.wire_range
        values.append((lo + hi) / 2)
    return values


def sensor_line(t_ms, values, tag="drvS"):
    body = ",".join(f"{v:f}" for v in values)
    return f"[{t_ms:08d}:{tag}] [{body}]\n".encode()


def feed(session, data, received=1.0):
    return session.feed(data, received)


def test_banner_is_skipped_and_the_id_kept():
    s = UrbiSession()
    events = feed(s, BANNER)
    assert events == [BannerDone("U597766392", tuple(s.banner))]
    assert s.ready and s.kernel_id == "U597766392" and len(s.banner) == 6
    assert s.kernel_version == (1, 0)
    s.check_version("urbi://x")


def test_a_kernel_2_banner_is_a_protocol_version_error():
    s = UrbiSession()
    feed(s, b"[00000001:start] *** URBI Kernel version 2.7 rev. 1\n[00000001:ident] *** ID: U1\n")
    with pytest.raises(ProtocolVersionError, match=r"kernel 2\.7"):
        s.check_version("urbi://x")


def test_tags_are_unique_per_connection_after_the_banner():
    # URBI tags are global: `stop drvS` from one client would stop every client's loop.
    a, b = UrbiSession(), UrbiSession()
    feed(a, BANNER)
    feed(b, BANNER.replace(b"U597766392", b"U111"))
    assert a.tags.sensors == "drvS_U597766392" and b.tags.sensors == "drvS_U111"
    assert b"stop drvS_U597766392;" in a.stop_streams()
    assert b"drvJ_U111: headPan.val" in b.joint_commands({"headPan": 0.0}, None)
    assert b.stop_motion_commands().endswith(b"stop drvJ_U111;\n")
    frame = feed(a, sensor_line(32, wire_sensor_values(), tag="drvS_U597766392"))
    assert isinstance(frame[0], SensorFrame)
    assert isinstance(
        feed(a, sensor_line(32, wire_sensor_values(), tag="drvS_U111"))[0], Unsolicited
    )


def test_unsolicited_battery_messages_update_the_battery():
    s = UrbiSession()
    feed(s, BANNER)
    assert feed(s, BATTERY) == [Battery(0.87)]
    frame = feed(s, sensor_line(139500, wire_sensor_values(), tag=s.tags.sensors))[0]
    assert frame.battery == 0.87


def test_replies_are_matched_by_our_tags_and_foreign_messages_are_ignored():
    s = UrbiSession()
    tag, data = s.request("headPan.val")
    assert data == f"{tag}: headPan.val;\n".encode()
    events = feed(
        s,
        b"[00001000:notag] 12.000000\n"  # someone else's untagged statement
        + f"[00001001:{tag}] 15.103027\n".encode()
        + b"[00001002] *** later-Urbi tagless prefix\n",
    )
    assert isinstance(events[0], Unsolicited)
    assert isinstance(events[1], Reply) and events[1].tag == tag
    assert events[1].message.value == pytest.approx(15.103027)
    assert isinstance(events[2], Unsolicited) and events[2].message.tag is None


def test_errors_on_our_command_tags_are_reported():
    s = UrbiSession()
    events = feed(s, b"[00001000:drvJ] !!! Unknown identifier: headPann.val\n")
    assert events == [RobotErrorEvent("drvJ", "Unknown identifier: headPann.val")]


def test_a_sensor_list_becomes_a_frame_in_si_units():
    s = UrbiSession()
    values = wire_sensor_values()
    values[SENSOR_ORDER.index("headPan")] = 45.0
    values[SENSOR_ORDER.index("distance")] = 80.0
    values[SENSOR_ORDER.index("pawLF")] = 1.0
    values[SENSOR_ORDER.index("chinSensor")] = 0.0
    values[SENSOR_ORDER.index("accelZ")] = -9.81
    (frame,) = feed(s, sensor_line(64, values), received=7.0)
    assert isinstance(frame, SensorFrame)
    assert frame.robot_time == 0.064 and frame.seq == 2 and frame.received == 7.0
    assert frame.joints["headPan"] == pytest.approx(math.pi / 4)
    assert set(frame.joints) == set(ers7.URBI_JOINT_ORDER)
    assert frame.distances["distance"] == pytest.approx(0.8)
    assert frame.buttons["pawLF"] is True and frame.buttons["chinSensor"] is False
    assert frame.accel[2] == pytest.approx(-9.81)
    assert set(frame.touch) == {"headSensor", "backSensorF", "backSensorM", "backSensorR"}


def test_per_device_sensor_tags_when_the_kernel_has_no_lists():
    s = UrbiSession()
    loop = s.start_sensors(lists=False)
    assert b"drvs0: legLF1.val" in loop
    values = wire_sensor_values()
    data = b"".join(f"[00000096:drvs{i}] {v:f}\n".encode() for i, v in enumerate(values))
    events = feed(s, data)
    assert len(events) == 1 and events[0].seq == 3
    assert events[0].joints["legLF1"] == pytest.approx(math.radians(values[0]))


def test_camera_and_audio_frames():
    s = UrbiSession()
    jpeg = b"\xff\xd8" + b"\x00" * 10 + b"\xff\xd9"
    pcm = np.arange(1024, dtype="<i2").tobytes()
    data = (
        b"[00000032:drvC] BIN %d jpeg 208 160\n" % len(jpeg) + jpeg
        + b"[00000032:drvA] BIN 2048 raw 2 16000 16 1\n" + pcm
        + b"[00000032:drvC] BIN 12 YCbCr 2 2\n" + bytes(range(12))
    )  # fmt: skip
    cam, audio, ycbcr = feed(s, data)
    assert isinstance(cam, CameraFrame)
    assert (cam.width, cam.height, cam.format) == (208, 160, "jpeg")
    assert cam.data == jpeg and cam.robot_time == 0.032 and cam.seq == 1
    assert isinstance(audio, AudioData) and audio.samples.shape == (512, 2)
    assert audio.samples[1, 0] == 2 and audio.rate == 16000
    assert ycbcr.format == "YCbCr" and ycbcr.data == bytes(range(12))


def test_fetching_frames_the_camera_loop_takes_them_and_a_reply_becomes_the_frame():
    s = UrbiSession()
    s.fetch_frames = True
    loop = s.start_camera_loop()
    parses(loop)
    assert b"emulator.expose()" in loop and b"camera.val" not in loop
    assert b"emulator.expose()" in s.start_camera_loop(fps=10)
    (taken,) = feed(s, b"[00000064:drvC] 64.000000\n")
    assert taken == Exposed(0.064)
    assert s.frame_request(0.064) == "emulator.frame(64)"
    jpeg = b"\xff\xd8" + b"\x00" * 10 + b"\xff\xd9"
    (reply,) = feed(s, b"[00000128:drvR1] BIN %d jpeg 208 160\n" % len(jpeg) + jpeg)
    frame = s.fetched_frame(reply.message, 0.064, 2.0)  # the time it was taken, not sent
    assert (frame.robot_time, frame.seq, frame.data, frame.received) == (0.064, 2, jpeg, 2.0)
    (bad,) = feed(s, b"[00000128:drvR2] 12.000000\n")
    with pytest.raises(CorruptFrame, match=r"camera frame at 0\.064 s: expected a jpeg"):
        s.fetched_frame(bad.message, 0.064, 2.0)
    s.fetch_frames = False  # a streaming session: a number on the camera tag is a fault
    assert [type(e) for e in feed(s, b"[00000096:drvC] 96.000000\n")] == [Fault]


def test_wrong_payloads_on_stream_tags_are_faults_not_crashes():
    s = UrbiSession()
    events = feed(
        s,
        b"[00000032:drvS] [1.000000,2.000000]\n"  # too short
        b"[00000032:drvC] 12.000000\n"  # not an image
        b"[00000032:drvA] BIN 4 raw 2 16000 8 2\n\x00\x00\x00\x00"  # 8-bit unsigned
        b"[00000032:drvC] BIN 11 YCbCr 2 2\n" + bytes(11),  # wrong size for 2x2
    )
    assert [type(e) for e in events] == [Fault] * 4


def test_garbage_is_reported_and_the_stream_resynchronises():
    s = UrbiSession()
    values = wire_sensor_values()
    data = (
        sensor_line(32, values)
        + b"\x00\xff garbage without a prefix\n"
        + b"[00000064:drvS] [1.0,2.0\n"  # truncated list
        + sensor_line(96, values)
    )
    events = feed(s, data)
    frames = [e for e in events if isinstance(e, SensorFrame)]
    assert [f.seq for f in frames] == [1, 3]
    assert any(isinstance(e, Fault) for e in events)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.integers(min_value=1, max_value=300), min_size=1, max_size=40))
def test_any_split_of_the_stream_gives_the_same_events(cuts):
    values = wire_sensor_values()
    stream = (
        BANNER + BATTERY + sensor_line(32, values)
        + b"[00000040:drvC] BIN 6 jpeg 2 2\n\n\n[\x00:]" + b"[00000050:drvR1] *** pong time=50.0\n"
        + sensor_line(64, values)
    )  # fmt: skip
    whole = [type(e) for e in feed(UrbiSession(), stream)]
    s, events, pos = UrbiSession(), [], 0
    for cut in cuts:
        events += feed(s, stream[pos : pos + cut])
        pos += cut
    events += feed(s, stream[pos:])
    assert [type(e) for e in events] == whole


@settings(max_examples=80, deadline=None)
@given(st.binary(max_size=400).filter(lambda b: b"BIN" not in b))  # a BIN may swallow bytes
def test_random_bytes_never_raise_and_a_good_frame_after_them_arrives(junk):
    values = wire_sensor_values()
    s = UrbiSession()
    events = feed(s, junk + b"\n" + sensor_line(12345678, values))
    frames = [e for e in events if isinstance(e, SensorFrame)]
    assert frames and frames[-1].robot_time == 12345.678


# ------------------------------------------------------------------------- command bytes


def parses(data: bytes) -> None:
    """Every statement the driver sends must parse as URBI 1.0 script."""
    out = parse_script(data)
    assert out and not [s for s in out if isinstance(s, ScriptError)], out


def test_stream_commands_are_valid_urbi():
    s = UrbiSession()
    for data in (
        s.start_sensors(True),
        s.start_sensors(False),
        s.start_audio(),
        s.start_battery(),
        s.camera_settings("YCbCr", 2),
        s.start_camera_loop(),
        s.start_camera_loop(fps=10),
        s.stop_streams(),
        s.ping()[1],
    ):
        parses(data)
    assert s.camera_settings("jpeg", 1).startswith(b"camera.format = 1;\ncamera.resolution = 1;")
    for fmt, res in (("png", 0), ("jpeg", 7)):
        with pytest.raises(InvalidCommand, match="unsupported camera format"):
            s.camera_settings(fmt, res)


def test_motion_commands_are_valid_urbi_and_in_wire_units():
    s = UrbiSession()
    joints = s.joint_commands(clamp_joints({"headPan": math.radians(30), "neck": -0.1}), 0.5)
    parses(joints)
    assert b"drvJ: headPan.val = 30 time:500," in joints
    parses(s.walk_commands(us.walk_plan(0.1, -0.5), 0.5))
    parses(s.estop_commands())
    assert s.estop_commands().endswith(b"motor off;\n")
    parses(s.led_commands("ledF1", 0.5) + s.motor_commands(True) + s.stop_streams())
    (chunk,) = s.speaker_commands(np.zeros((100, 2), np.int16))
    assert chunk.startswith(b"drvK: speaker.val = BIN 400 raw 2 16000 16 1;")
    parses(chunk)


def test_sound_is_cut_into_chunks_the_kernel_can_receive():
    chunks = UrbiSession().speaker_commands(np.zeros((16000, 2), np.int16))  # 1 s = 64000 B
    sizes = [int(c.split(b"BIN ")[1].split(b" ")[0]) for c in chunks]
    assert sum(sizes) == 64000 and max(sizes) <= 15360 and all(n % 4 == 0 for n in sizes)


def test_walk_commands_bound_the_walk_on_the_robot():
    plan = us.walk_plan(0.08, 0.0)
    s = UrbiSession()
    data = s.walk_commands(plan, 0.5)
    assert b"robot.stopwalk();" in data and b"drvW: robot.walk(500)," in data
    assert b"robot.walkspeed = %d;" % round(plan.walk_period * 1000) in data
    back = s.walk_commands(us.walk_plan(-0.08, 1.0), 0.25)
    assert b"robot.walk(-250)," in back and b"robot.turn(250)," in back
    assert s.walk_commands(plan, 0.5) == data  # renewed walks reuse the bytes built once...
    feed(s, BANNER)
    tagged = s.walk_commands(plan, 0.5)  # ...made with the connection's own tags
    assert tagged == data.replace(b"drvW:", b"drvW_U597766392:")


@pytest.mark.parametrize(
    ("forward", "turn"), [(0.16, 0.0), (0.08, 0.0), (-0.05, 0.0), (0.0, 1.0), (0.0, -0.3)]
)
def test_the_speed_model_realises_the_requested_speed(forward, turn):
    plan = us.walk_plan(forward, turn)
    assert plan.forward == pytest.approx(forward, rel=0.02)
    assert plan.turn == pytest.approx(turn, rel=0.02)
    again = us.walk_plan(plan.forward, plan.turn)
    assert again == plan  # realised speeds map to the same plan: renewals do not restart


def test_the_speed_model_caps_at_the_maximum_and_ignores_creeping():
    fast = us.walk_plan(1.0, 10.0)
    assert fast.forward == pytest.approx(ers7.WALK.max_forward)
    assert fast.turn == pytest.approx(ers7.WALK.max_turn)
    assert fast.walk_period == ers7.WALK.min_period
    crawl = us.walk_plan(0.001, 0.0)
    assert crawl.walk_dir == 0 and crawl.forward == 0.0


def test_requests_are_the_tagged_statements_of_their_expressions_every_time():
    from protocols.urbi import commands
    from protocols.urbi.commands import CommandError

    s = UrbiSession()
    for expr in ("emulator.advance(32)", " emulator.advance(32) ", "headPan.val", "ping") * 2:
        tag, data = s.request(expr)
        assert data == commands.statement(expr, tag)
    tags = {s.request("emulator.advance(32)")[0] for _ in range(5)}
    assert len(tags) == 5  # a new tag each time, however the bytes are built
    for _ in range(2):  # a bad expression is refused each time, never remembered
        with pytest.raises(CommandError):
            s.request("a;\nb")
    assert s.stop_walk_commands() == commands.call("robot.stopwalk") + commands.call(
        "robot.stopturn")

"""The Tekkotsu session and its unit table, sans-I/O: packets built by protocols.tekkotsu's
encoders in, the driver's events (SI units, radians, robot time) out; commands out as the bytes
the robot's decoders read back."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from aibo_driver.errors import InvalidCommand
from aibo_driver.tekkotsu import units
from aibo_driver.tekkotsu.session import (
    CAMERA,
    ESTOP,
    GUI,
    MICROPHONE,
    WORLD_STATE,
    GuiReply,
    RobotEStop,
    TekkotsuSession,
)
from aibo_driver.types import CameraFrame, SensorFrame
from aibo_driver.urbi.session import AudioData, BannerDone, Fault
from protocols import ers7
from protocols.tekkotsu import (
    EStopRequestDecoder,
    EStopState,
    GuiCommandDecoder,
    HeadDecoder,
    MenuItem,
    MicFrame,
    Refresh,
    SpeakerDecoder,
    WalkDecoder,
    body,
    encode_estop,
    encode_gui,
    encode_image,
    encode_sound,
    encode_world_state,
)
from protocols.tekkotsu.commands import WALK_MAX_FORWARD, WALK_MAX_TURN
from protocols.tekkotsu.image import Channel, ImagePacket
from protocols.tekkotsu.worldstate import WorldState, WorldState2005


def _packet(time_ms: int = 64000) -> WorldState:
    outputs = [0.0] * body.NUM_OUTPUTS
    outputs[body.output_index("headPan")] = 0.5
    outputs[body.output_index("legRH2")] = -0.25
    sensors = [0.0] * body.NUM_SENSORS
    sensors[body.sensor_index("distanceNear")] = 250.0  # mm
    sensors[body.sensor_index("accelZ")] = -9.81
    sensors[body.sensor_index("PowerRemain")] = 0.75
    buttons = [0.0] * body.NUM_BUTTONS
    buttons[body.button_index("pawLH")] = 1.0
    buttons[body.button_index("headSensor")] = 0.25  # raw 30 / 120
    buttons[body.button_index("backSensorM")] = 0.1  # raw 15 / 150
    duties = [0.0] * body.NUM_PID_JOINTS
    return WorldState("ERS-7", time_ms, time_ms // 8, outputs, sensors, buttons, duties)


def test_a_world_state_packet_becomes_a_sensor_frame_in_si():
    session = TekkotsuSession()
    wire = encode_world_state(_packet())
    events = session.feed(WORLD_STATE, wire[:100], 1.0) + session.feed(WORLD_STATE, wire[100:], 2.0)
    (frame,) = events
    assert isinstance(frame, SensorFrame)
    assert (frame.robot_time, frame.seq, frame.received) == (64.0, 2000, 2.0)
    assert list(frame.joints) == list(ers7.URBI_JOINT_ORDER)
    assert frame.joints["headPan"] == 0.5 and frame.joints["legRH2"] == -0.25
    assert frame.distances["distanceNear"] == pytest.approx(0.25)  # m
    assert frame.accel[2] == pytest.approx(-9.81)
    assert frame.touch["headSensor"] == pytest.approx(30.0)  # raw AD, as URBI reports it
    assert frame.touch["backSensorM"] == pytest.approx(15.0)
    assert frame.buttons["pawLH"] and not frame.buttons["pawLF"]
    assert frame.battery == 0.75 and session.latest_time == 64.0


def test_the_2005_layout_gives_the_same_frame():
    packet = _packet()
    old = WorldState2005(
        packet.time_ms, packet.outputs[:18], packet.sensors, packet.buttons, packet.duties
    )
    (new_frame,) = TekkotsuSession().feed(WORLD_STATE, encode_world_state(packet), 0.0)
    (old_frame,) = TekkotsuSession("2005").feed(WORLD_STATE, encode_world_state(old), 0.0)
    assert old_frame == new_frame


def test_garbage_is_a_fault_and_the_stream_goes_on():
    session = TekkotsuSession()
    events = session.feed(WORLD_STATE, encode_world_state(_packet(32)), 0.0)
    events += session.feed(WORLD_STATE, b"\x00junk!" + encode_world_state(_packet(64)), 0.0)
    assert [type(e) for e in events] == [SensorFrame, Fault, SensorFrame]
    short = WorldState("ERS-7", 96, 1, (0.0,) * 3, (), (), ())  # not an ERS-7's arrays
    (fault,) = session.feed(WORLD_STATE, encode_world_state(short), 0.0)
    assert isinstance(fault, Fault) and "not an ERS-7 packet" in fault.text


def _image(channels, width=208, height=160, encoding=0, compression=1) -> bytes:
    return encode_image(ImagePacket(encoding, compression, width, height, 3200, 7, channels))


def test_a_colour_jpeg_becomes_a_jpeg_camera_frame():
    bgr = np.zeros((160, 208, 3), np.uint8)
    bgr[:, 104:] = (0, 0, 255)
    jpeg = cv2.imencode(".jpg", bgr)[1].tobytes()
    (frame,) = TekkotsuSession().feed(
        CAMERA, _image((Channel(208, 160, 4, 0, "JPEGColor", jpeg),)), 5.0
    )
    assert isinstance(frame, CameraFrame)
    assert (frame.robot_time, frame.width, frame.height, frame.format) == (3.2, 208, 160, "jpeg")
    assert frame.bgr()[80, 150, 2] > 200 and frame.bgr()[80, 50, 2] < 50
    broken = _image((Channel(208, 160, 4, 0, "JPEGColor", jpeg[:-40]),))
    (fault,) = TekkotsuSession().feed(CAMERA, broken, 0.0)
    assert isinstance(fault, Fault) and "corrupt JPEG" in fault.text


def test_raw_planes_become_a_ycbcr_frame_with_the_colour_planes_upsampled():
    y = np.arange(208 * 160, dtype=np.uint32).astype(np.uint8).reshape(160, 208)
    u = np.full((80, 104), 90, np.uint8)
    v = np.full((80, 104), 200, np.uint8)
    channels = (
        Channel(208, 160, 4, 0, "RawImage", y.tobytes()),
        Channel(104, 80, 3, 1, "RawImage", u.tobytes()),
        Channel(104, 80, 3, 2, "RawImage", v.tobytes()),
    )
    (frame,) = TekkotsuSession().feed(CAMERA, _image(channels, compression=0), 0.0)
    assert frame.format == "YCbCr" and (frame.width, frame.height) == (208, 160)
    ycbcr = np.frombuffer(frame.data, np.uint8).reshape(160, 208, 3).astype(float)
    # Tekkotsu's full-range planes arrive in URBI's studio range (ers7.URBI_YCBCR), rounded
    assert np.abs(ycbcr[:, :, 0] - (16 + y.astype(float) * 219 / 255)).max() <= 0.5
    assert (ycbcr[:, :, 1] == round(128 + (90 - 128) * 224 / 255)).all()
    assert (ycbcr[:, :, 2] == round(128 + (200 - 128) * 224 / 255)).all()
    assert frame.bgr().shape == (160, 208, 3)


def test_a_grayscale_jpeg_is_a_ycbcr_frame_without_colour():
    gray = np.full((80, 104), 128, np.uint8)
    jpeg = cv2.imencode(".jpg", gray)[1].tobytes()
    packet = _image((Channel(104, 80, 3, 0, "JPEGGrayscale", jpeg),), 104, 80, encoding=1)
    (frame,) = TekkotsuSession().feed(CAMERA, packet, 0.0)
    ycbcr = np.frombuffer(frame.data, np.uint8).reshape(80, 104, 3)
    assert frame.format == "YCbCr" and abs(int(ycbcr[40, 50, 0]) - 128) <= 2
    assert (ycbcr[:, :, 1:] == 128).all()


def _mic() -> bytes:
    samples = np.arange(1024, dtype="<i2").reshape(512, 2)
    return encode_sound(MicFrame(16000, 16, True, samples.tobytes()))


def test_microphone_frames_are_stamped_from_world_state_then_counted():
    session = TekkotsuSession()
    session.feed(WORLD_STATE, encode_world_state(_packet(3200)), 0.0)
    events = session.feed(MICROPHONE, _mic() * 3, 1.0)
    assert [type(e) for e in events] == [AudioData] * 3
    assert [round(e.robot_time, 3) for e in events] == [3.2, 3.232, 3.264]
    assert events[0].samples.shape == (512, 2) and events[0].samples[1, 0] == 2
    session.feed(WORLD_STATE, encode_world_state(_packet(4000)), 0.0)  # 22 frames missing
    (late,) = session.feed(MICROPHONE, _mic(), 2.0)
    assert late.robot_time == 4.0  # starts again from WorldState: the gap shows


def test_in_lockstep_the_count_alone_stamps_the_microphone():
    session = TekkotsuSession(lockstep=True)
    session.feed(WORLD_STATE, encode_world_state(_packet(3200)), 0.0)
    session.feed(MICROPHONE, _mic(), 0.0)
    session.feed(WORLD_STATE, encode_world_state(_packet(4000)), 0.0)  # a burst ran ahead
    (chunk,) = session.feed(MICROPHONE, _mic(), 0.0)
    assert chunk.robot_time == pytest.approx(3.232)


def test_the_first_menu_is_the_banner_and_estop_lines_are_states():
    session = TekkotsuSession()
    menu = Refresh("TekkotsuMon", (MenuItem("Walk Remote Control", description=("walk",)),))
    banner, reply = session.feed(GUI, encode_gui(menu), 0.0)
    assert banner == BannerDone(
        "Tekkotsu", ("Tekkotsu ControllerGUI menu 'TekkotsuMon'", "Walk Remote Control: walk")
    )
    assert reply == GuiReply(menu)
    assert session.feed(GUI, encode_gui(menu), 0.0) == [GuiReply(menu)]
    events = session.feed(ESTOP, encode_estop(EStopState(True)) + b"off\n", 0.0)
    assert events == [RobotEStop(True), RobotEStop(False)] and session.robot_estop is False


def test_walk_speeds_become_fractions_of_tekkotsus_maxima():
    f, r, fwd, turn = units.walk_fractions(0.09, -0.9)
    assert f == pytest.approx(0.09 / WALK_MAX_FORWARD) and r == pytest.approx(-0.5)
    assert (fwd, turn) == (pytest.approx(0.09), pytest.approx(-0.9))
    f, r, fwd, turn = units.walk_fractions(5.0, 5.0)  # clamped to what the walk does
    assert fwd == pytest.approx(min(WALK_MAX_FORWARD, ers7.WALK.max_forward))
    assert turn == pytest.approx(min(WALK_MAX_TURN, ers7.WALK.max_turn))
    decoder = WalkDecoder()
    decoder.feed(TekkotsuSession.walk(0.5, -0.25))
    commands = [(c.code, c.value) for c in decoder.messages()]
    assert commands == [("f", 0.5), ("s", 0.0), ("r", -0.25)]


@pytest.mark.parametrize(
    ("joint", "angle", "code"),
    [("headPan", 0.7, "p"), ("headPan", -1.0, "p"), ("headTilt", 0.5, "r"),
     ("headTilt", -0.2, "r"), ("neck", -0.6, "t"), ("neck", 0.0, "t")],
)  # fmt: skip
def test_head_targets_become_the_head_servers_fractions(joint, angle, code):
    decoder = HeadDecoder()
    decoder.feed(TekkotsuSession.head({joint: angle}))
    (command,) = decoder.messages()
    low, high = ers7.joint(joint).limit
    back = abs(command.value) * (high if command.value > 0 else low)  # as the robot moves it
    assert command.code == code and back == pytest.approx(angle, abs=1e-6)


def test_only_head_joints_have_a_head_command():
    with pytest.raises(InvalidCommand, match="not a head joint"):
        TekkotsuSession.head({"legLF1": 0.1})


def test_gui_estop_speaker_and_camera_commands_are_the_servers_bytes():
    gui = GuiCommandDecoder()
    gui.feed(TekkotsuSession.start_behaviour("Raw Cam Server") + TekkotsuSession.advance(32))
    gui.feed(TekkotsuSession.camera_settings("YCbCr", 1, 10.0))
    lines = [(c.verb, c.argument) for c in gui.messages()]
    assert lines[:2] == [("select", '"-Raw Cam Server"'), ("set", "emulator.advance=32")]
    assert ("set", "vision.rawcam.y_skip=2") in lines  # 104x80
    assert ("set", "vision.rawcam.compression=none") in lines
    assert ("set", "vision.rawcam.interval=100") in lines
    estop = EStopRequestDecoder()
    estop.feed(TekkotsuSession.estop_request("start") + TekkotsuSession.estop_request("stop"))
    assert [m.request for m in estop.messages()] == ["start", "stop"]
    speaker = SpeakerDecoder()
    speaker.feed(TekkotsuSession.speaker(np.arange(3000, dtype=np.int16), 16000))
    frames = list(speaker.messages())
    assert [len(f.data) for f in frames] == [2048, 2048, 1904]
    data = b"".join(f.data for f in frames)
    assert (np.frombuffer(data, "<i2") == np.arange(3000)).all()
    with pytest.raises(InvalidCommand):
        TekkotsuSession.camera_settings("png", 0, None)


def test_camera_resolutions_map_to_layer_skips():
    assert [units.camera_skip(r) for r in (0, 1, 2)] == [1, 2, 3]
    with pytest.raises(InvalidCommand):
        units.camera_skip(3)

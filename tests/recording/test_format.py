"""The recording format: schemas Foxglove reads, exact codecs, events, files of format 1 still
replayed, and a reader that survives truncation and corruption (fuzzed)."""

import contextlib
import itertools
import json
import math
from pathlib import Path

import jsonschema
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from aibo_driver import BadArgument, InvalidCommand, Unsupported, connect
from aibo_driver.perception.perceiver import Observation
from aibo_driver.recording import messages, writer
from aibo_driver.recording.messages import (
    AUDIO_TOPIC,
    CAMERA_JPEG_TOPIC,
    CAMERA_RAW_TOPIC,
    META_SUFFIX,
    OBSERVATION_TOPIC,
    SCHEMAS,
    SENSORS_TOPIC,
    TF_TOPIC,
    BadRecording,
    audio_from_message,
    audio_from_records,
    audio_records,
    camera_from_message,
    camera_from_records,
    camera_records,
    decode_foxglove,
    observation_from_message,
    observation_message,
    sensors_from_message,
    sensors_message,
    to_ns,
)
from aibo_driver.recording.replay import RecordingReader, ReplayRobot
from aibo_driver.recording.writer import Recorder
from aibo_driver.types import AudioChunk, CameraFrame, SensorFrame

URL = "emulator://?lockstep=1&seed=11"
#: 0.8 s of the lockstep emulator (seed 5) as the format-1 recorder wrote it, before format 2.
FORMAT1 = Path(__file__).parent / "data" / "format1.mcap"


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    """2 s of the lockstep emulator, flushed every 0.1 s of robot time, with brain events."""
    path = tmp_path_factory.mktemp("format") / "short.mcap"
    with connect(URL) as robot, Recorder(robot, path, url=URL, flush_interval=0.1) as rec:
        robot.motors_on()
        for i in range(20):
            rec.advance(0.1)
            rec.write_event("/brain/option", {"name": "explore", "step": i, "q": [0.5, None]})
    return path


def _messages(path):
    with RecordingReader(path) as reader:
        return list(reader.messages())


def validate(value, schema):
    jsonschema.Draft202012Validator(schema).validate(value)


# ---------------------------------------------------------------------------- the file


def test_every_message_matches_its_schema_and_robot_time(short):
    messages = _messages(short)
    assert {m.topic for m in messages} == {
        CAMERA_JPEG_TOPIC,
        CAMERA_JPEG_TOPIC + META_SUFFIX,
        SENSORS_TOPIC,
        AUDIO_TOPIC,
        AUDIO_TOPIC + META_SUFFIX,
        OBSERVATION_TOPIC,
        TF_TOPIC,  # the embedded emulator's ground truth
        "/brain/option",
    }
    for m in messages:
        assert m.log_time == m.publish_time
        if m.schema.startswith("foxglove."):
            assert m.message_encoding == "protobuf"
            decoded = decode_foxglove(m.schema, m.data)
            stamps = [t.timestamp for t in getattr(decoded, "transforms", [decoded])]
            assert stamps and all(m.log_time == s.seconds * 10**9 + s.nanos for s in stamps)
            continue
        msg = m.json()
        validate(msg, SCHEMAS[m.schema])
        stamp = msg["timestamp"]
        assert m.log_time == stamp["sec"] * 10**9 + stamp["nsec"]
        assert m.log_time == to_ns(msg["robot_time"])


def test_each_frame_follows_its_meta_at_the_same_log_time(short):
    messages = _messages(short)
    for before, m in itertools.pairwise(messages):
        if m.topic in (CAMERA_JPEG_TOPIC, AUDIO_TOPIC):
            assert before.topic == m.topic + META_SUFFIX and before.log_time == m.log_time


def test_streams_use_foxglove_schemas_with_the_robot_formats(short):
    by_topic = {}
    for m in _messages(short):
        by_topic.setdefault(m.topic, []).append(m)
    image = by_topic[CAMERA_JPEG_TOPIC][0]
    assert image.schema == "foxglove.CompressedImage"
    decoded = decode_foxglove(image.schema, image.data)
    assert decoded.format == "jpeg" and decoded.frame_id == "camera"
    assert decoded.data[:2] == b"\xff\xd8"  # a JPEG start marker: the bytes as they came
    meta = by_topic[CAMERA_JPEG_TOPIC + META_SUFFIX][0]
    assert meta.schema == "aibo.ImageMeta"
    assert (meta.json()["width"], meta.json()["height"]) == (208, 160)
    assert by_topic[AUDIO_TOPIC][0].schema == "foxglove.RawAudio"
    sound = decode_foxglove("foxglove.RawAudio", by_topic[AUDIO_TOPIC][0].data)
    assert (sound.format, sound.sample_rate, sound.number_of_channels) == ("pcm-s16", 16000, 2)
    assert set(by_topic[AUDIO_TOPIC + META_SUFFIX][0].json()) >= {"seq", "gap", "robot_time"}
    obs = by_topic[OBSERVATION_TOPIC][0]
    assert obs.channel_metadata["version"] == str(Observation.VERSION)
    assert tuple(json.loads(obs.channel_metadata["fields"])) == Observation.FIELDS
    assert len(obs.json()["vector"]) == len(Observation.FIELDS)
    events = [m.json() for m in by_topic["/brain/option"]]
    assert [e["step"] for e in events] == list(range(20))
    assert events[3]["q"] == [0.5, None] and events[3]["name"] == "explore"


def test_a_closed_file_has_the_summary_seeking_readers_need(short):
    messages = _messages(short)
    with open(short, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(messages)
        assert len(summary.chunk_indexes) >= 10  # flushed every 0.1 s of robot time
        for schema in summary.schemas.values():
            if schema.name.startswith("foxglove."):
                assert schema.encoding == "protobuf"
            else:
                assert schema.encoding == "jsonschema"
                assert json.loads(schema.data) == SCHEMAS[schema.name]
        assert {c.message_encoding for c in summary.channels.values()} == {"json", "protobuf"}
        times = [msg.log_time for _, _, msg in reader.iter_messages(log_time_order=True)]
    assert len(times) == len(messages) and times == sorted(times)
    with RecordingReader(short) as ours:
        list(ours.messages())
        assert ours.complete and not ours.truncated
        assert ours.metadata["aibo.recording"]["url"] == URL
        assert ours.metadata["aibo.recording"]["format"] == "2"


def test_a_format_1_file_still_replays():
    """Files from before the official schemas: JSON camera and audio with the extras inside."""
    with RecordingReader(FORMAT1) as reader:
        old = list(reader.messages())
        assert "format" not in reader.metadata["aibo.recording"]
    assert {m.message_encoding for m in old} == {"json"}
    robot = ReplayRobot(FORMAT1)  # real-time player: check it opens; then lockstep below
    robot.close()
    with ReplayRobot(FORMAT1, speed=None) as robot:
        frames, chunks, equal = set(), 0, 0
        for _ in range(20):
            robot.advance(0.032)
            image = robot.camera()
            if image is not None:
                assert image.format == "jpeg" and image.data[:2] == b"\xff\xd8"
                frames.add(image.seq)
            chunks += sum(1 for _ in robot.audio(timeout=0))
            recorded = robot.recorded_observation()
            live = robot.observe().to_vector(np.float64)
            equal += recorded is not None and np.array_equal(recorded, live, equal_nan=True)
        assert robot.stats.protocol_errors == 0
    assert len(frames) >= 15 and chunks >= 15 and equal >= 15


def test_reader_refuses_what_is_not_a_recording(tmp_path):
    with pytest.raises(BadRecording, match="cannot open"):
        RecordingReader(tmp_path / "missing.mcap")
    other = tmp_path / "other.mcap"
    other.write_bytes(b"PK\x03\x04 a zip file, not MCAP")
    with pytest.raises(BadRecording, match="not an MCAP file"):
        RecordingReader(other)


# ---------------------------------------------------------------------------- codecs


def _json_round_trip(msg):
    return json.loads(json.dumps(msg, allow_nan=False))


def test_codecs_round_trip_frames_exactly():
    frame = SensorFrame(
        robot_time=12.345,
        seq=385,
        joints={"headPan": 0.25, "neck": -1.1},
        touch={"headSensor": 3.0},
        buttons={"pawLF": True, "chinSensor": False},
        distances={"distance": math.nan, "distanceNear": 0.31},
        accel=(0.1, -0.2, -9.81),
        battery=None,
    )
    back = sensors_from_message(_json_round_trip(sensors_message(frame)))
    assert math.isnan(back.distances["distance"])
    same = {**back.distances, "distance": 0.0} == {**frame.distances, "distance": 0.0}
    assert same and back.battery is None
    assert (back.robot_time, back.seq, back.joints, back.accel) == (
        12.345,
        385,
        frame.joints,
        frame.accel,
    )

    rng = np.random.default_rng(1)
    raw = CameraFrame(
        1.5, 47, 52, 40, "YCbCr", rng.integers(0, 256, 52 * 40 * 3, np.uint8).tobytes()
    )
    jpeg = CameraFrame(1.5, 47, 208, 160, "jpeg", b"\xff\xd8 not decoded here \xff\xd9")
    for image in (raw, jpeg):
        meta, frame = camera_records(image)
        assert meta.topic == frame.topic + META_SUFFIX and meta.ns == frame.ns == to_ns(1.5)
        back = camera_from_records(frame.topic, json.loads(meta.data), frame.data, frame.ns)
        assert back == image
        validate(json.loads(meta.data), SCHEMAS[meta.schema])
        with pytest.raises(BadRecording, match="meta is for"):
            camera_from_records(frame.topic, json.loads(meta.data), frame.data, frame.ns + 1)
    assert camera_records(raw)[1].topic == CAMERA_RAW_TOPIC
    assert decode_foxglove("foxglove.RawImage", camera_records(raw)[1].data).encoding == "8UC3"

    samples = rng.integers(-32768, 32768, (512, 2)).astype(np.int16)
    chunk = AudioChunk(2.048, 64, 16000, samples, gap=3)
    meta, sound = audio_records(chunk)
    back = audio_from_records(_json_round_trip(json.loads(meta.data)), sound.data, sound.ns)
    assert (back.robot_time, back.seq, back.rate, back.gap) == (2.048, 64, 16000, 3)
    assert back.samples.dtype == np.int16 and np.array_equal(back.samples, samples)

    vector = rng.normal(size=len(Observation.FIELDS))
    vector[[0, 1]] = [3.5, 0.0]
    vector[8] = math.nan  # ball.x when the ball is not visible
    obs = Observation.from_vector(vector)
    back = observation_from_message(_json_round_trip(observation_message(obs)))
    assert np.array_equal(back, obs.to_vector(np.float64), equal_nan=True)


def test_recorder_refuses_bad_arguments_and_events(tmp_path):
    with connect(URL) as robot:
        with pytest.raises(InvalidCommand, match="compression"):
            Recorder(robot, tmp_path / "a.mcap", compression="gzip")
        with pytest.raises(InvalidCommand, match="flush_interval"):
            Recorder(robot, tmp_path / "a.mcap", flush_interval=0)
        with pytest.raises(InvalidCommand, match="chunk_size"):
            Recorder(robot, tmp_path / "a.mcap", chunk_size=10)
        with pytest.raises(BadArgument, match="directory exists") as bad_path:
            Recorder(robot, tmp_path / "missing" / "a.mcap")
        assert isinstance(bad_path.value.__cause__, FileNotFoundError)
        assert not (tmp_path / "a.mcap").exists()
        rec = Recorder(robot, tmp_path / "b.mcap")
        with pytest.raises(InvalidCommand, match="topic"):
            rec.write_event(SENSORS_TOPIC, {"x": 1})
        with pytest.raises(InvalidCommand, match="topic"):
            rec.write_event(AUDIO_TOPIC + META_SUFFIX, {"x": 1})
        with pytest.raises(InvalidCommand, match="set by the recorder"):
            rec.write_event("/brain/x", {"robot_time": 1.0})
        with pytest.raises(InvalidCommand, match="JSON"):
            rec.write_event("/brain/x", {"x": object()})
        with pytest.raises(InvalidCommand, match=">= 0"):
            rec.write_event("/brain/x", {"x": 1}, robot_time=-1.0)
        with pytest.raises(InvalidCommand, match="camera format"):
            rec.write_camera(CameraFrame(1.0, 31, 2, 2, "png", b"\x89PNG"))
        rec.write_event("/brain/x", {"x": math.nan, "q": np.array([np.float32(0.5), 2.0])})
        rec.close()
        with pytest.raises(InvalidCommand, match="closed"):
            rec.write_event("/brain/x", {"x": 1})
    events = [m.json() for m in _messages(tmp_path / "b.mcap") if m.topic == "/brain/x"]
    assert [(e["x"], e["q"]) for e in events] == [(None, [0.5, 2.0])]  # NaN is stored as null
    with connect(URL) as robot, Recorder(robot, tmp_path / "c.mcap") as rec:
        with pytest.raises(InvalidCommand, match=r"dt >= 0\.001"):
            rec.advance(0.0)
        with pytest.raises(InvalidCommand, match=r"dt >= 0\.001"):
            rec.advance(math.nan)
        with pytest.raises(Unsupported, match="capture"):
            rec.start()  # a lockstep robot does not stream by itself


def test_the_writer_still_exports_the_format_names_replay_imports():
    for name in messages.__all__:
        if name in writer.__all__:
            assert getattr(writer, name) is getattr(messages, name)
    # the names users imported from the writer before format 2 (the format-1 encoders are gone)
    before = {"AUDIO_TOPIC", "CAMERA_JPEG_TOPIC", "CAMERA_RAW_TOPIC", "OBSERVATION_TOPIC",
              "RECORDING_METADATA", "SCHEMAS", "SENSORS_TOPIC", "STREAM_TOPICS", "BadRecording",
              "audio_from_message", "camera_from_message", "observation_from_message",
              "observation_message", "sensors_from_message", "sensors_message", "to_ns"}
    assert before <= set(writer.__all__) <= set(messages.__all__) | {"Recorder", "RecorderStats",
                                                                     "LogLines"}


# ---------------------------------------------------------------------------- fuzzing


@pytest.fixture(scope="module")
def original(short):
    data = short.read_bytes()
    return data, [(m.topic, m.log_time, m.data) for m in _messages(short)]


@settings(max_examples=60, deadline=None)
@given(cut=st.floats(0.0, 1.0))
def test_a_truncated_file_reads_a_prefix_of_its_messages(original, tmp_path_factory, cut):
    data, full = original
    path = tmp_path_factory.mktemp("cut") / "cut.mcap"
    path.write_bytes(data[: max(8, int(len(data) * cut))])
    with RecordingReader(path) as reader:
        got = [(m.topic, m.log_time, m.data) for m in reader.messages()]
        assert got == full[: len(got)]
        assert reader.truncated or len(path.read_bytes()) == len(data)


@settings(max_examples=80, deadline=None)
@given(flips=st.lists(st.tuples(st.floats(0.0, 1.0), st.integers(1, 255)), min_size=1, max_size=4))
def test_a_corrupted_file_reads_or_raises_bad_recording(original, tmp_path_factory, flips):
    data = bytearray(original[0])
    for where, mask in flips:
        data[min(len(data) - 1, 8 + int((len(data) - 8) * where))] ^= mask
    path = tmp_path_factory.mktemp("flip") / "flip.mcap"
    path.write_bytes(bytes(data))
    try:
        with RecordingReader(path) as reader:
            for m in reader.messages():
                _decode(m)
    except BadRecording:
        pass


def _decode(m):
    if m.message_encoding == "protobuf":
        decode_foxglove(m.schema, m.data)
        return
    msg = m.json()
    if m.topic == SENSORS_TOPIC:
        sensors_from_message(msg)
    elif m.topic == OBSERVATION_TOPIC:
        observation_from_message(msg)


_JSON = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(2**70), 2**70)
    | st.sampled_from([10**400, -(10**400), 2**64, 1e300, 1.8446744073709552e10])
    | st.floats(allow_nan=False)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


def _format1_message(topic):
    with RecordingReader(FORMAT1) as reader:
        return next(m for m in reader.messages() if m.topic == topic).json()


_IMAGE = camera_records(CameraFrame(1.0, 31, 4, 2, "jpeg", b"xy"))
_RAW = camera_records(CameraFrame(1.0, 31, 1, 1, "YCbCr", b"abc"))
_SOUND = audio_records(AudioChunk(1.0, 31, 16000, np.zeros((4, 2), np.int16)))
_VALID = {
    SENSORS_TOPIC: sensors_message(
        SensorFrame(1.0, 31, {"neck": 0.1}, {"headSensor": 0.0}, {"pawLF": False}, {}, (0, 0, -9.8))
    ),
    "format1 " + CAMERA_JPEG_TOPIC: _format1_message(CAMERA_JPEG_TOPIC),
    "format1 " + AUDIO_TOPIC: _format1_message(AUDIO_TOPIC),
    CAMERA_JPEG_TOPIC: json.loads(_IMAGE[0].data),
    CAMERA_RAW_TOPIC: json.loads(_RAW[0].data),
    AUDIO_TOPIC: json.loads(_SOUND[0].data),
    OBSERVATION_TOPIC: {"timestamp": {"sec": 1, "nsec": 0}, "robot_time": 1.0, "vector": [1.0]},
}
_NS1 = to_ns(1.0)
_DECODERS = {
    SENSORS_TOPIC: (sensors_from_message, SensorFrame),
    "format1 " + CAMERA_JPEG_TOPIC: (
        lambda m: camera_from_message(CAMERA_JPEG_TOPIC, m),
        CameraFrame,
    ),
    "format1 " + AUDIO_TOPIC: (audio_from_message, AudioChunk),
    CAMERA_JPEG_TOPIC: (
        lambda m: camera_from_records(CAMERA_JPEG_TOPIC, m, _IMAGE[1].data, _NS1),
        CameraFrame,
    ),
    CAMERA_RAW_TOPIC: (
        lambda m: camera_from_records(CAMERA_RAW_TOPIC, m, _RAW[1].data, _NS1),
        CameraFrame,
    ),
    AUDIO_TOPIC: (lambda m: audio_from_records(m, _SOUND[1].data, _NS1), AudioChunk),
    OBSERVATION_TOPIC: (observation_from_message, np.ndarray),
}


@settings(max_examples=200, deadline=None)
@given(data=st.binary(max_size=64), schema=st.sampled_from(
    ["foxglove.CompressedImage", "foxglove.RawImage", "foxglove.RawAudio", "foxglove.Log"]
))
def test_the_protobuf_decoder_reads_or_raises_bad_recording(data, schema):
    with contextlib.suppress(BadRecording):
        decode_foxglove(schema, data)


@settings(max_examples=300, deadline=None)
@given(data=st.data())
def test_decoders_accept_valid_messages_and_reject_the_rest(data):
    topic = data.draw(st.sampled_from(sorted(_VALID)))
    decode, kind = _DECODERS[topic]
    assert isinstance(decode(_VALID[topic]), kind)
    field = data.draw(st.sampled_from(sorted(_VALID[topic])))
    for candidate in ({**_VALID[topic], field: data.draw(_JSON)}, data.draw(_JSON)):
        with contextlib.suppress(BadRecording):
            assert isinstance(decode(candidate), kind)



@pytest.mark.parametrize("topic", sorted(set(_VALID) - {OBSERVATION_TOPIC}))  # no time read
@pytest.mark.parametrize("huge", [10**400, 1e300, 2**64 / 1e9, -(10**400)])
def test_a_huge_robot_time_is_a_bad_recording_not_an_overflow(topic, huge):
    decode, _ = _DECODERS[topic]
    with pytest.raises(BadRecording):
        decode({**_VALID[topic], "robot_time": huge})


@pytest.mark.parametrize("field", ["battery", "joints"])
def test_a_huge_json_int_in_a_reading_is_a_bad_recording(field):
    msg = _VALID[SENSORS_TOPIC]
    value = 10**400 if field == "battery" else {"neck": 10**400}
    with pytest.raises(BadRecording):
        sensors_from_message({**msg, field: value})


@pytest.mark.parametrize("huge", [10**400, 1e300, 2**64 / 1e9])
def test_a_time_beyond_mcap_nanoseconds_is_an_invalid_command(huge):
    with pytest.raises(InvalidCommand):
        to_ns(huge)

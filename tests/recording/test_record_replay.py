"""Record a minute of the lockstep emulator, replay it through the Robot API, and get the very
observations the robot made live; plus the replay backend's own behaviour."""

import dataclasses
import time

import numpy as np
import pytest
from mcap.writer import Writer

from aibo_driver import BadUrl, RobotAPI, Timeout, Unsupported, connect
from aibo_driver.perception.perceiver import Observation
from aibo_driver.recording.replay import RecordingReader, ReplayRobot
from aibo_driver.recording.writer import (
    AUDIO_TOPIC,
    CAMERA_JPEG_TOPIC,
    CAMERA_RAW_TOPIC,
    OBSERVATION_TOPIC,
    SENSORS_TOPIC,
    BadRecording,
    Recorder,
)
from protocols import ers7

URL = "emulator://?lockstep=1&seed=5"
CYCLE = ers7.TIMING.cycle
CYCLES = round(60.0 / CYCLE)


def _behave(robot, i):
    """Walk, turn and look around, so that the recording has motion, sound and the ball."""
    if i % 40 == 0:
        robot.walk(0.12, 1.0 if (i // 40) % 2 else -0.8)
        robot.head(pan=0.6 * np.sin(i / 90), neck=-0.4 * (1 + np.cos(i / 70)), duration=0.5)


def _plain(frame):
    return dataclasses.replace(frame, received=0.0)


@pytest.fixture(scope="module")
def minute(tmp_path_factory):
    """One minute of robot time: the file, and every observation and frame seen live."""
    path = tmp_path_factory.mktemp("minute") / "minute.mcap"
    live, sensors, images = [], [], []
    with connect(URL) as robot:
        robot.motors_on()
        rec = Recorder(robot, path, url=URL)
        live.append(robot.observe().to_vector(np.float64))
        for i in range(CYCLES):
            _behave(robot, i)
            robot.advance(CYCLE)
            rec.capture()
            live.append(robot.observe().to_vector(np.float64))
            sensors.append(_plain(robot.sensors()))
            images.append(_plain(robot.camera()))
        rec.close()
        stats = rec.stats
    return path, np.array(live), sensors, images, stats


def test_a_minute_records_every_stream_at_full_rate(minute):
    path, live, _, _, stats = minute
    assert stats.last_time - stats.start_time == pytest.approx(60.0, abs=1e-9)
    counts = stats.messages
    assert counts[SENSORS_TOPIC] == counts[CAMERA_JPEG_TOPIC] == counts[OBSERVATION_TOPIC]
    assert counts[SENSORS_TOPIC] == CYCLES + 1  # the start, then one per 32 ms cycle
    assert counts[AUDIO_TOPIC] >= CYCLES  # 512-sample chunks: one per cycle, none lost
    assert stats.audio_gaps == stats.sensor_frames_missed == stats.errors == 0
    with RecordingReader(path) as reader:
        per_topic: dict[str, list[int]] = {}
        for m in reader.messages():
            per_topic.setdefault(m.topic, []).append(m.log_time)
        assert reader.complete
    for topic, times in per_topic.items():
        assert times == sorted(times), topic
    gaps = np.diff(per_topic[SENSORS_TOPIC])
    assert set(gaps.tolist()) == {round(CYCLE * 1e9)}  # robot time, one frame every cycle
    assert live.shape == (CYCLES + 1, 58)


def test_replay_gives_the_live_observations_and_frames_bit_for_bit(minute):
    path, live, sensors, images, _ = minute
    replay = connect(f"replay://{path}?speed=max")
    assert isinstance(replay, ReplayRobot) and isinstance(replay, RobotAPI)
    with replay:
        assert replay.lockstep and replay.time() == pytest.approx(0.032)
        replayed = [replay.observe().to_vector(np.float64)]
        recorded = [replay.recorded_observation()]
        for i in range(CYCLES):
            replay.advance(CYCLE)
            replayed.append(replay.observe().to_vector(np.float64))
            recorded.append(replay.recorded_observation())
            assert _plain(replay.sensors()) == sensors[i]
            assert _plain(replay.camera()) == images[i]
        assert replay.finished
        stats = replay.stats
    # recomputed from the replayed frames == recorded == what the robot observed live
    assert np.array_equal(np.array(replayed), live, equal_nan=True)
    assert np.array_equal(np.array(recorded), live, equal_nan=True)
    assert stats.sensor_frames == stats.camera_frames == CYCLES + 1
    assert stats.audio_gaps == 0 and stats.protocol_errors == 0
    # the minute was not trivial: the head and legs moved, the sound and the view changed
    spread = np.nanmax(live, axis=0) - np.nanmin(live, axis=0)
    for name in (
        "joints.headPan",
        "joints.neck",
        "joints.legLF1",
        "tone.left_db",
        "ball.pink_fraction",
    ):
        assert spread[Observation.FIELDS.index(name)] > 0, name


def test_a_replay_in_real_time_streams_at_the_recorded_pace(minute):
    path = minute[0]
    with connect(f"replay://{path}?speed=4") as replay:
        assert not replay.lockstep
        with pytest.raises(Unsupported, match="speed=max"):
            replay.advance(0.1)
        t0, w0 = replay.time(), time.monotonic()
        seen = []
        while time.monotonic() - w0 < 0.6:
            frame = replay.wait_sensors(timeout=1.0)
            assert frame is not None
            seen.append(frame.robot_time)
            assert replay.time() - frame.robot_time < 1.0  # played when its time came
        elapsed = time.monotonic() - w0
        played = replay.time() - t0
        assert played == pytest.approx(4 * elapsed, rel=0.2)
        assert seen == sorted(seen) and seen[-1] - seen[0] > 1.5  # > 1.5 s of robot time
        assert len(list(replay.audio(timeout=0))) >= 0.5 * played / CYCLE
        assert not replay.finished


def test_a_replay_is_read_only_but_stop_and_estop_are_harmless(minute):
    with connect(f"replay://{minute[0]}?speed=max") as replay:
        for call in (
            replay.motors_on,
            replay.motors_off,
            lambda: replay.set_joints({"headPan": 0.1}),
            lambda: replay.head(pan=0.1),
            lambda: replay.walk(0.1, 0.0),
            lambda: replay.set_led("ledF1", 1.0),
            lambda: replay.play_sound(np.zeros(160, np.int16)),
        ):
            with pytest.raises(Unsupported, match="read-only"):
                call()
        replay.stop()
        assert not replay.estop_active
        replay.estop()
        assert replay.estop_active
        replay.release_estop()
        assert not replay.estop_active
        assert replay.ping() == 0.0 and replay.connected and replay.reconnects == 0
        assert replay.command_expiry == 0.5
    assert not replay.connected


def test_replay_urls_take_relative_and_quoted_paths(tmp_path, minute, monkeypatch):
    target = tmp_path / "a dir" / "take 1.mcap"
    target.parent.mkdir()
    target.write_bytes(minute[0].read_bytes())
    monkeypatch.chdir(tmp_path)
    for url in ("replay://a%20dir/take%201.mcap?speed=max", f"replay://{target}?speed=max"):
        with connect(url) as replay:
            assert replay.path.endswith("take 1.mcap") and replay.lockstep


def test_replay_urls_and_files_are_checked(tmp_path, minute):
    for url in (f"replay://{minute[0]}?speed=fast", f"replay://{minute[0]}?loop=1", "replay://"):
        with pytest.raises(BadUrl):
            connect(url)
    with pytest.raises(BadRecording, match="cannot open"):
        connect(f"replay://{tmp_path}/nothing.mcap")
    (tmp_path / "text.mcap").write_text("hello")
    with pytest.raises(BadRecording, match="not an MCAP"):
        connect(f"replay://{tmp_path}/text.mcap")
    # an MCAP file without messages plays, but has no sensor frame to give
    with open(tmp_path / "empty.mcap", "wb") as f:
        writer = Writer(f)
        writer.start()
        writer.finish()
    with connect(f"replay://{tmp_path}/empty.mcap?speed=max") as replay:
        replay.advance(1.0)
        with pytest.raises(Timeout):
            replay.sensors(timeout=0.05)


def test_raw_ycbcr_frames_replay_to_the_same_observations(tmp_path):
    url = "emulator://?lockstep=1&seed=9&camera=YCbCr&resolution=1"
    live = []
    with connect(url) as robot:
        robot.motors_on()
        rec = Recorder(robot, tmp_path / "raw.mcap", url=url)
        for i in range(40):
            robot.head(pan=0.02 * i, duration=0.1)
            robot.advance(CYCLE)
            rec.capture()
            live.append(robot.observe().to_vector(np.float64))
        assert robot.camera().format == "YCbCr"
        rec.close()
    assert rec.stats.messages[CAMERA_RAW_TOPIC] == 41
    with connect(f"replay://{tmp_path}/raw.mcap?speed=max") as replay:
        replay.observe()
        replayed = []
        for _ in range(40):
            replay.advance(CYCLE)
            replayed.append(replay.observe().to_vector(np.float64))
        assert (replay.camera().format, replay.camera().width) == ("YCbCr", 104)
    assert np.array_equal(np.array(replayed), np.array(live), equal_nan=True)


def test_recorder_advance_records_every_cycle_of_a_long_step(tmp_path):
    with connect(URL) as robot:
        rec = Recorder(robot, tmp_path / "steps.mcap", flush_interval=0.2)
        rec.advance(1.0)  # one call: 31 whole cycles and 8 ms, each cycle captured
        rec.close()
    assert rec.stats.messages[SENSORS_TOPIC] == 1 + 31
    assert rec.stats.sensor_frames_missed == 0 and rec.stats.chunks_flushed >= 4  # 0.2 s apart


@pytest.mark.realtime
def test_real_time_recording_keeps_every_stream(tmp_path):
    with connect("emulator://?seed=2") as robot:
        rec = Recorder(robot, tmp_path / "rt.mcap", flush_interval=0.2)
        rec.start()
        deadline = time.monotonic() + 1.5
        while time.monotonic() < deadline:
            rec.write_event("/brain/tick", {"pc": time.monotonic()})
            time.sleep(0.1)
        rec.close()
    counts = rec.stats.messages
    assert min(counts[t] for t in (SENSORS_TOPIC, CAMERA_JPEG_TOPIC, AUDIO_TOPIC)) >= 10
    assert counts[OBSERVATION_TOPIC] == counts[SENSORS_TOPIC]  # one per sensor frame
    assert counts["/brain/tick"] >= 10 and rec.stats.errors == 0
    with RecordingReader(tmp_path / "rt.mcap") as reader:
        topics = [m.topic for m in reader.messages()]
        assert reader.complete
    assert topics.count(AUDIO_TOPIC) == counts[AUDIO_TOPIC]

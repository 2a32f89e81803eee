"""Segmented recordings: each segment a complete MCAP file, a directory replayed as one
recording, a killed recorder losing at most its open segment, and that segment recovered by the
``mcap`` package's reader."""

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from aibo_driver import AiboError, BadArgument, InvalidCommand, connect
from aibo_driver.recording import cli as record_cli
from aibo_driver.recording.replay import SegmentedReader, open_recording
from aibo_driver.recording.segments import (
    MANIFEST,
    SegmentPolicy,
    is_complete,
    list_segments,
    parse_size,
    recover,
    salvage,
)
from aibo_driver.recording.writer import (
    OBSERVATION_TOPIC,
    RECORDING_METADATA,
    SENSORS_TOPIC,
    BadRecording,
    Recorder,
)
from protocols import ers7

URL = "emulator://?lockstep=1&seed=6"
CYCLE = ers7.TIMING.cycle
NS = 1_000_000_000
ROOT = Path(__file__).resolve().parents[2]


def _record(path, seconds=3.5, **segmenting):
    """``seconds`` of the lockstep emulator walking and looking around, recorded to ``path``."""
    with connect(URL) as robot:
        robot.motors_on()
        rec = Recorder(robot, path, url=URL, **segmenting)
        for i in range(round(seconds / CYCLE)):
            if i % 40 == 0:
                robot.walk(0.12, 0.8)
                robot.head(pan=0.5 * np.sin(i / 20), duration=0.4)
            rec.advance(CYCLE)
        rec.close()
    return rec


def _plain(frame):
    return dataclasses.replace(frame, received=0.0)


def _summary(path):
    """What a seeking reader finds: the summary (None if it has none)."""
    with open(path, "rb") as f:
        return make_reader(f).get_summary()


def _messages(path):
    with open_recording(path) as reader:
        return [(m.topic, m.log_time, m.sequence, m.data) for m in reader.messages()]


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """The same 3.5 s recorded whole, in 1 s segments, and in 64 KiB segments."""
    root = tmp_path_factory.mktemp("segments")
    whole = _record(root / "whole.mcap")
    timed = _record(root / "timed", segment_seconds=1.0)
    sized = _record(root / "sized", segment_bytes=64 * 1024, chunk_size=16 * 1024)
    return whole, timed, sized


def test_segments_split_at_the_duration_and_each_opens_in_a_seeking_reader(recordings):
    _, timed, _ = recordings
    assert [os.path.basename(p) for p in timed.segments] == [
        f"timed_{i:04d}.mcap" for i in range(4)
    ]
    assert list_segments(timed.path) == timed.segments
    previous = None
    total = 0
    for path in timed.segments:
        summary = _summary(path)
        assert summary is not None and summary.chunk_indexes  # complete, indexed
        with open(path, "rb") as f:
            reader = make_reader(f)
            times = [m.log_time for _, _, m in reader.iter_messages()]
            meta = {m.name: m.metadata for m in reader.iter_metadata()}[RECORDING_METADATA]
        start = int(meta["start_time_ns"])  # when the segment opened
        assert max(times) - start < NS  # it holds its second of robot time
        if previous is None:
            assert start == round(timed.start_time * NS)
        else:
            assert min(times) >= start >= previous + NS
        previous = start
        total += summary.statistics.message_count
    assert total == sum(timed.stats.messages.values())
    manifest = json.loads((Path(timed.path) / MANIFEST).read_text())
    assert manifest["finished"] and manifest["open"] is None
    names = [os.path.basename(p) for p in timed.segments]
    assert [s["file"] for s in manifest["segments"]] == names
    assert sum(s["bytes"] for s in manifest["segments"]) == timed.stats.bytes_written


def test_segments_split_at_the_size(recordings):
    _, _, sized = recordings
    sizes = [os.path.getsize(p) for p in sized.segments]
    assert len(sizes) >= 4
    for size in sizes[:-1]:  # past the bound by less than one chunk (about 16 KiB compressed)
        assert 64 * 1024 <= size < 64 * 1024 + 24 * 1024
    assert sizes[-1] < 64 * 1024 + 24 * 1024
    assert all(_summary(p) is not None for p in sized.segments)


def test_a_directory_of_segments_replays_as_the_unsegmented_recording(recordings):
    whole, timed, sized = recordings
    expected = _messages(whole.path)
    assert len(expected) > 400
    assert _messages(timed.path) == expected  # message by message, across the segments
    assert _messages(sized.path) == expected
    assert _messages(os.path.join(timed.path, "*.mcap")) == expected  # a glob of them
    # and through the Robot API: the same robot time, frames and observations, cycle by cycle
    urls = (f"replay://{whole.path}?speed=max", f"replay://{timed.path}?speed=max")
    with connect(urls[0]) as one, connect(urls[1]) as many:
        assert many.start_time == one.start_time
        assert many.recording["url"] == URL and many.recording["segment"] == "0"
        steps = 0
        while not one.finished:
            assert one.advance(CYCLE) == many.advance(CYCLE)
            assert _plain(one.sensors()) == _plain(many.sensors())
            assert np.array_equal(
                one.observe().to_vector(np.float64),
                many.observe().to_vector(np.float64),
                equal_nan=True,
            )
            assert np.array_equal(
                one.recorded_observation(), many.recorded_observation(), equal_nan=True
            )
            steps += 1
        assert many.finished and steps >= round(3.5 / CYCLE)


def test_one_segment_replays_alone_from_its_own_start(recordings):
    _, timed, _ = recordings
    second = timed.segments[1]
    with connect(f"replay://{second}?speed=max") as replay:
        meta = replay.recording
        assert int(meta["start_time_ns"]) > int(meta["recording_start_time_ns"])
        assert replay.start_time == int(meta["start_time_ns"]) / NS
        replay.advance(CYCLE)
        assert replay.sensors().robot_time >= replay.start_time


def _wait_for(proc, path, timeout=40.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists():
            return
        if proc.poll() is not None:
            pytest.fail(f"recorder exited early: {proc.stderr.read().decode()}")
        time.sleep(0.05)
    pytest.fail(f"{path} did not appear in {timeout} s")


def test_a_killed_segmented_recorder_loses_at_most_its_open_segment(tmp_path, capsys):
    out = tmp_path / "killed"
    cmd = [sys.executable, "-m", "aibo_driver.recording.cli", "emulator://?seed=4", str(out)]
    cmd += ["--segment-seconds", "1", "--flush-interval", "0.25"]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        _wait_for(proc, out / "killed_0002.mcap")  # two segments closed: ~2 s of robot time
        time.sleep(0.6)  # into the third, past a few flushes
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    segments = list_segments(out)
    *closed, torn = segments
    assert len(closed) >= 2
    for path in closed:  # open in a seeking reader without repair
        assert is_complete(path) and _summary(path).statistics.message_count > 0
    assert not is_complete(torn)
    manifest = json.loads((out / MANIFEST).read_text())
    assert not manifest["finished"] and manifest["open"] == os.path.basename(torn)
    assert [s["file"] for s in manifest["segments"]] == [os.path.basename(p) for p in closed]
    # replay://DIR plays it all as one recording: robot time continues across the segments
    with SegmentedReader(segments) as reader:
        played = list(reader.messages())
        assert reader.torn == [torn] and reader.truncated and not reader.complete
    sensors = [m.log_time for m in played if m.topic == SENSORS_TOPIC]
    gaps = np.diff(sensors)
    assert np.all(gaps > 0) and gaps.max() < 0.5 * NS
    salvaged = len(played) - sum(_summary(p).statistics.message_count for p in closed)
    assert salvaged > 0  # the open segment gave what it had flushed
    with connect(f"replay://{out}?speed=max") as replay:
        while not replay.finished:
            replay.advance(0.5)
        assert replay.sensors().robot_time == sensors[-1] / NS
    # `aibo record --recover DIR` rewrites the torn segment complete, keeping the original
    assert record_cli.main(["--recover", str(out)]) == 0
    err = capsys.readouterr().err
    assert f"{torn}: recovered {salvaged} messages" in err
    assert err.count("complete, nothing to recover") == len(closed)
    assert Path(torn + ".torn").exists() and is_complete(torn)
    assert _summary(torn).statistics.message_count == salvaged
    assert list_segments(out) == segments
    assert [m.data for m in open_recording(out).messages()] == [m.data for m in played]


def test_recover_rewrites_a_torn_file_with_the_mcap_reader(recordings, tmp_path):
    whole, _, _ = recordings
    data = Path(whole.path).read_bytes()
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(data[: len(data) * 2 // 3])  # cut inside a chunk: that chunk is dropped
    assert not is_complete(torn)
    kept = [r for r in salvage(torn) if type(r).__name__ == "Message"]
    fixed = tmp_path / "fixed.mcap"
    assert recover(torn, fixed) == len(kept) > 100
    assert is_complete(fixed) and _summary(fixed).statistics.message_count == len(kept)
    assert _messages(fixed) == _messages(whole.path)[: len(kept)]  # a prefix, nothing altered
    with open_recording(fixed) as reader:
        list(reader.messages())
        assert reader.metadata[RECORDING_METADATA]["url"] == URL
    assert record_cli.main(["--recover", str(fixed)]) == 0  # complete: left alone
    assert not (tmp_path / "fixed.mcap.torn").exists()


def test_bad_segment_arguments_raise_typed_errors(tmp_path):
    for kwargs in (
        {},
        {"seconds": 0},
        {"seconds": float("nan")},
        {"seconds": "1"},
        {"bytes": 1000},
        {"bytes": 1.5e6},
        {"bytes": True},
    ):
        with pytest.raises(InvalidCommand):
            SegmentPolicy(**kwargs)
    assert issubclass(InvalidCommand, BadArgument) and issubclass(BadArgument, AiboError)
    assert parse_size("100M") == 100 << 20 and parse_size("512k") == 512 << 10
    assert parse_size("1GiB") == 1 << 30 and parse_size("65536") == 65536
    for text in ("", "10X", "-1M", "M", "1e6"):
        with pytest.raises(InvalidCommand, match="not a size"):
            parse_size(text)
    with connect(URL) as robot:
        with pytest.raises(InvalidCommand, match="segment seconds"):
            Recorder(robot, tmp_path / "r", segment_seconds=-1)
        with pytest.raises(BadArgument, match=r"without the \.mcap suffix"):
            Recorder(robot, tmp_path / "r.mcap", segment_seconds=1)
        (tmp_path / "busy").mkdir()
        (tmp_path / "busy" / "busy_0000.mcap").write_bytes(b"")
        with pytest.raises(BadArgument, match="already holds a recording"):
            Recorder(robot, tmp_path / "busy", segment_seconds=1)
    (tmp_path / "empty").mkdir()
    for where in (tmp_path / "empty", tmp_path / "empty" / "*.mcap", tmp_path / "no*such"):
        with pytest.raises(BadRecording, match=r"no segments|no \.mcap file"):
            open_recording(where)
    (tmp_path / "text").mkdir()
    (tmp_path / "text" / "text_0000.mcap").write_text("hello")
    with pytest.raises(BadRecording, match="not an MCAP"):
        connect(f"replay://{tmp_path}/text")
    with pytest.raises(BadRecording, match="not an MCAP"):
        recover(tmp_path / "text" / "text_0000.mcap", tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()


def test_aibo_record_refuses_bad_segment_usage(tmp_path, capsys):
    def refused(*argv, says):
        assert record_cli.main(list(argv)) == 2
        err = capsys.readouterr().err
        assert says in err and "Traceback" not in err

    out = str(tmp_path / "out")
    refused(URL, out, "--seconds", "1", "--segment-seconds", "0", says="segment seconds")
    refused(URL, out, "--seconds", "1", "--segment-bytes", "10X", says="not a size")
    refused(URL, out, "--seconds", "1", "--segment-bytes", "1K", says="64 KiB")
    refused(URL, out + ".mcap", "--seconds", "1", "--segment-seconds", "1", says="a directory")
    assert not os.path.exists(out) and not os.path.exists(out + ".mcap")
    refused("--recover", out, says="no such file")
    refused("--recover", out, URL, says="takes no URL")
    refused(URL, says="give URL and OUT")
    (tmp_path / "junk.mcap").write_text("hello")
    refused("--recover", str(tmp_path / "junk.mcap"), says="not an MCAP")
    # an existing recording is overwritten only with --force, and only its own files go
    args = [URL, out, "--seconds", "1.5", "--segment-seconds", "1"]
    assert record_cli.main(args) == 0
    assert "recorded 1.5 s of robot time to 2 segments" in capsys.readouterr().err
    (tmp_path / "out" / "notes.txt").write_text("mine")
    refused(*args, says="--force")
    assert record_cli.main([*args, "--force"]) == 0
    assert (tmp_path / "out" / "notes.txt").read_text() == "mine"
    assert len(list_segments(out)) == 2 and all(is_complete(p) for p in list_segments(out))
    assert {m[0] for m in _messages(out)} >= {SENSORS_TOPIC, OBSERVATION_TOPIC}


def test_a_segment_torn_before_its_header_plays_empty_and_recovers(recordings, tmp_path):
    whole, timed, _ = recordings
    out = tmp_path / "timed"
    out.mkdir()
    for path in timed.segments:
        (out / os.path.basename(path)).write_bytes(Path(path).read_bytes())
    (out / "timed_0004.mcap").write_bytes(b"\x89MC")  # killed as it opened the next segment
    assert _messages(out) == _messages(whole.path)
    assert record_cli.main(["--recover", str(out / "timed_0004.mcap")]) == 0
    assert is_complete(out / "timed_0004.mcap") and _messages(out) == _messages(whole.path)

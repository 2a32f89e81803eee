"""``aibo record``: the command in-process, and as a process that is stopped (SIGTERM: a complete
file) or killed (SIGKILL: a file readable up to its last flushed chunk)."""

import argparse
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from aibo_driver import connect
from aibo_driver.recording import cli as record_cli
from aibo_driver.recording.replay import RecordingReader, repair
from aibo_driver.recording.writer import OBSERVATION_TOPIC, SENSORS_TOPIC
from protocols import ers7

URL = "emulator://?lockstep=1&seed=4"
ROOT = Path(__file__).resolve().parents[2]


def test_aibo_record_registers_and_records_a_lockstep_robot(tmp_path, capsys):
    parser = argparse.ArgumentParser(prog="aibo")
    sub = parser.add_subparsers(dest="command")
    record_cli.add_parser(sub)  # what aibo_cli does for `aibo record`
    out = tmp_path / "two.mcap"
    args = parser.parse_args(["record", URL, str(out), "--seconds", "2"])
    assert record_cli.run(args) == 0
    assert "recorded 2.0 s of robot time" in capsys.readouterr().err
    with RecordingReader(out) as reader:
        sensors = [m for m in reader.messages() if m.topic == SENSORS_TOPIC]
        assert reader.complete
    assert len(sensors) == 1 + round(2.0 / ers7.TIMING.cycle)


def test_aibo_record_refuses_bad_usage_without_touching_files(tmp_path, capsys):
    out = tmp_path / "keep.mcap"
    out.write_bytes(b"precious")
    assert record_cli.main([URL, str(out), "--seconds", "1"]) == 2
    assert "--force" in capsys.readouterr().err and out.read_bytes() == b"precious"
    assert record_cli.main([URL, str(tmp_path / "new.mcap")]) == 2  # lockstep needs --seconds
    assert "--seconds" in capsys.readouterr().err and not (tmp_path / "new.mcap").exists()
    assert record_cli.main(["nosuch://robot", str(tmp_path / "x.mcap"), "--seconds", "1"]) == 1
    assert "bad robot URL" in capsys.readouterr().err


@pytest.mark.parametrize("seconds", ["0", "-1", "nan", "inf"])
def test_aibo_record_refuses_a_bad_duration(tmp_path, capsys, seconds):
    out = tmp_path / "x.mcap"
    assert record_cli.main([URL, str(out), f"--seconds={seconds}"]) == 2
    assert "--seconds must be a finite number > 0" in capsys.readouterr().err
    assert not out.exists()


def test_aibo_record_says_what_to_check_for_a_path_it_cannot_write(tmp_path, capsys):
    out = tmp_path / "no such dir" / "x.mcap"
    assert record_cli.main([URL, str(out), "--seconds", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("aibo record: cannot write the recording") and "directory exists" in err
    assert "Traceback" not in err


def _start(url, out, *extra):
    cmd = [sys.executable, "-m", "aibo_driver.recording.cli", url, str(out), *extra]
    return subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _wait_for_size(proc, out, size, timeout=40.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if out.exists() and out.stat().st_size >= size:
            return
        if proc.poll() is not None:
            pytest.fail(f"recorder exited early: {proc.stderr.read().decode()}")
        time.sleep(0.05)
    pytest.fail(f"{out} did not reach {size} bytes in {timeout} s")


def test_a_killed_recorder_leaves_a_file_readable_up_to_its_last_flush(tmp_path):
    out = tmp_path / "killed.mcap"
    proc = _start(URL, out, "--seconds", "3600", "--flush-interval", "0.25")
    try:
        _wait_for_size(proc, out, 400_000)  # a few seconds of robot time flushed
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == -signal.SIGKILL
    with RecordingReader(out) as reader:
        messages = list(reader.messages())
        assert not reader.complete and reader.truncated  # no footer, no summary
    sensors = [m.log_time for m in messages if m.topic == SENSORS_TOPIC]
    assert len(sensors) > 50
    assert np.all(np.diff(sensors) == round(ers7.TIMING.cycle * 1e9))  # nothing lost inside
    # the killed file replays, and gives the observations recorded before the kill
    compared = 0
    with connect(f"replay://{out}?speed=max") as replay:
        replay.observe()
        while not replay.finished:
            now = replay.advance(ers7.TIMING.cycle)
            live = replay.observe().to_vector(np.float64)
            recorded = replay.recorded_observation()
            if recorded is not None and recorded[0] == now:  # its capture survived whole
                assert np.array_equal(live, recorded, equal_nan=True)
                compared += 1
    assert compared >= len(sensors) - 2
    assert sum(m.topic == OBSERVATION_TOPIC for m in messages) >= len(sensors) - 1
    # repaired, it has the summary and indexes that seeking readers (Foxglove) use
    fixed = tmp_path / "repaired.mcap"
    assert repair(out, fixed) == len(messages)
    with open(fixed, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary().statistics.message_count == len(messages)
        copied = [
            (c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages(log_time_order=False)
        ]
    assert copied == [(m.topic, m.log_time, m.data) for m in messages]
    with RecordingReader(fixed) as again:
        list(again.messages())
        assert again.complete and again.metadata["aibo.recording"]["url"] == URL


def test_sigterm_ends_a_real_time_recording_with_a_complete_file(tmp_path):
    out = tmp_path / "stopped.mcap"
    proc = _start("emulator://?seed=4", out, "--flush-interval", "0.2")
    try:
        _wait_for_size(proc, out, 60_000)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
    assert proc.returncode == 0, err.decode()
    assert "recorded" in err.decode()
    with RecordingReader(out) as reader:
        topics = {m.topic for m in reader.messages()}
        assert reader.complete
    assert {SENSORS_TOPIC, OBSERVATION_TOPIC} <= topics

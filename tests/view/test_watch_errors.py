"""A failing watcher of an experiment (a closed recorder, a full disk, a bug) never stops the
run: the brain's channels count the refusals per sink and the other sinks still get them."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import pytest

from aibo_driver import connect
from aibo_driver.recording.replay import RecordingReader
from aibo_driver.recording.writer import Recorder
from brain.aibo.experiments import EVENT_LOG, run_experiment
from brain.aibo.view import BrainChannels

pytestmark = pytest.mark.timeout(120)

URL = "emulator://?lockstep=1&seed=3"


class _FullDisk:
    """A sink whose every write fails as a full disk does."""

    def write_record(self, record: object) -> None:
        raise OSError(28, "No space left on device")


def test_a_closed_recorder_or_a_full_disk_is_counted_and_the_other_sinks_still_get_records(
    tmp_path: Path,
) -> None:
    with connect(URL) as robot:
        closed = Recorder(robot, tmp_path / "closed.mcap", url=URL, observations=False,
                          derived=False)
        closed.close()
        with Recorder(robot, tmp_path / "kept.mcap", url=URL, observations=False,
                      derived=False) as kept:
            channels = BrainChannels(robot, [closed, _FullDisk(), kept])
            channels({"kind": "start", "t": 0.0})
            channels({"kind": "pat", "t": 0.5, "reward": 1.0})
    assert channels.errors == [2, 2, 0]
    assert channels.published == 2
    with RecordingReader(tmp_path / "kept.mcap") as reader:
        topics = [m.topic for m in reader.messages() if m.topic.startswith("/brain/")]
    assert topics == ["/brain/run", "/brain/pat"]


def test_an_experiment_goes_on_when_its_watcher_fails(tmp_path: Path) -> None:
    calls = []

    @contextlib.contextmanager
    def attach(robot):
        def broken(record):
            calls.append(record["kind"])
            raise RuntimeError("a watcher's bug")

        yield broken

    results = run_experiment("1", tmp_path, seed=3, minutes=0.2, attach=attach)
    kinds = [json.loads(line)["kind"] for line in (tmp_path / EVENT_LOG).read_text().splitlines()]
    assert kinds[-1] == "end" and calls == kinds[1:]  # every record after the header was watched
    assert results["experiment"] == "1"


class _Kept:
    """A sink that keeps what it is handed."""

    def __init__(self) -> None:
        self.records: list = []

    def write_record(self, record: object) -> None:
        self.records.append(record)


@pytest.mark.timeout(60)
def test_in_real_time_the_brains_start_is_a_sensor_frames_time_not_the_clocks_estimate():
    import time

    with connect("emulator://?seed=3") as robot:
        robot.sensors(timeout=10)
        time.sleep(0.3)
        kept = _Kept()
        channels = BrainChannels(robot, [kept])
        frame = robot.sensors(timeout=0)
        channels({"kind": "start", "t": 0.0})
        after = robot.sensors(timeout=0)
    start = kept.records[0].ns / 1e9
    assert start in (pytest.approx(frame.robot_time), pytest.approx(after.robot_time))

"""The speaker accepts an upload (at its own 16 kHz or resampled) and queues it."""

import numpy as np
import pytest


def tone(rate: int, seconds: float = 1.0) -> np.ndarray:
    t = np.arange(int(rate * seconds)) / rate
    return (6000 * np.sin(2 * np.pi * 880 * t)).astype(np.int16)


def test_an_upload_reports_its_duration_at_any_rate(robot):
    assert robot.play_sound(tone(16000)) == pytest.approx(1.0)
    assert robot.play_sound(tone(8000, 0.5), rate=8000) == pytest.approx(0.5, abs=0.01)


@pytest.mark.urbi_only
def test_a_speaker_upload_is_queued(robot, settle):
    assert robot.play_sound(tone(16000)) == 1.0
    settle(0.1)
    remain = robot.request("speaker.remain").value
    assert remain > 0, "speaker.remain should count the queued milliseconds"
    assert robot.stats.robot_errors == 0

"""The speaker accepts an upload and queues it."""

import numpy as np


def test_a_speaker_upload_is_queued(robot, settle):
    t = np.arange(16000) / 16000
    tone = (6000 * np.sin(2 * np.pi * 880 * t)).astype(np.int16)  # 1 s, 880 Hz
    assert robot.play_sound(tone) == 1.0
    settle(0.1)
    remain = robot.request("speaker.remain").value
    assert remain > 0, "speaker.remain should count the queued milliseconds"
    assert robot.stats.robot_errors == 0

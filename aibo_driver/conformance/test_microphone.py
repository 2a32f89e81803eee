"""The microphone: 16 kHz stereo 16-bit buffers of 32 ms, continuous at full rate."""

import numpy as np

N_CHUNKS = 40  # 1.28 s of sound


def test_microphone_format(robot, settle):
    list(robot.audio(timeout=0))
    settle(0.1)
    chunk = next(robot.audio(timeout=2.0))
    assert chunk.rate == 16000
    assert chunk.samples.shape == (512, 2) and chunk.samples.dtype == np.int16


def test_microphone_is_continuous_over_many_chunks(robot, settle):
    list(robot.audio(timeout=0))  # start from now
    chunks = []
    if robot.lockstep:
        robot.advance(N_CHUNKS * 0.032)
        chunks = list(robot.audio(timeout=0))
    else:
        for chunk in robot.audio(timeout=2.0):
            chunks.append(chunk)
            if len(chunks) == N_CHUNKS:
                break
    assert len(chunks) >= N_CHUNKS
    assert [c.gap for c in chunks] == [0] * len(chunks)
    seqs = [c.seq for c in chunks]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))
    assert np.concatenate([c.samples for c in chunks]).std() > 0  # a live microphone hisses

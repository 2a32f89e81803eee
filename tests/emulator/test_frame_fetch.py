"""Frames taken now and rendered later (``emulator.expose()`` / ``emulator.frame(ms)``).

A driver with ``frames=fetch`` runs its camera loop on ``emulator.expose()`` and fetches only the
frames it looks at. Each must be byte for byte the frame ``camera.val`` would have sent at that
time, whether or not the frames between were ever rendered: the noise is drawn when a frame is
taken, the pixels are worked out from what was taken.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from emulator.urbi.kernel import Kernel
from emulator.world.simulation import World
from protocols.urbi import ErrorMessage, ImageMessage, NumberMessage, UrbiDecoder
from tests.emulator.test_exchanges import Recorder


def _walking_world(seed: int) -> World:
    world = World(seed=seed)
    world.walk(3.0)
    world.turn(2.0)
    return world


def test_a_frame_taken_and_developed_later_is_the_frame_camera_made_then() -> None:
    streamed, taken = _walking_world(5), _walking_world(5)
    shots = []
    for step in range(40):
        streamed.step()
        taken.step()
        frame = streamed.camera()
        shot = taken.expose()
        if step % 7 == 3:  # every frame is taken, one in seven developed, some of them late
            shots.append((frame, shot))
    for frame, shot in reversed(shots):
        assert np.array_equal(taken.develop(shot), frame)


def test_exposing_checks_the_size_as_rendering_does() -> None:
    world = World(seed=1)
    with pytest.raises(ValueError, match="integers"):
        world.expose(208.0, 160)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="outside"):
        world.expose(5000, 160)


def _kernel_run(script: bytes, cycles: int, fetch_at: list[int] | None = None) -> list:
    """Messages a lockstep kernel (seed 3) sends for ``script`` then ``cycles`` cycles, the robot
    walking; with ``fetch_at``, ``emulator.frame(ms)`` of those cycles' times is asked for
    two cycles later (as a pipelined driver does, behind the advance computed ahead)."""
    world = World(seed=3)
    kernel = Kernel(world, lockstep=True, battery_monitor=False)
    out = Recorder()
    session = kernel.connect(out)
    kernel.receive(session, b"motors on; robot.walk(20000),\n" + script)
    times = []
    for i in range(cycles):
        kernel.cycle()
        times.append(kernel.time_ms)
        if fetch_at is not None and i - 2 in fetch_at:
            kernel.receive(session, b"F%d: emulator.frame(%d);\n" % ((times[i - 2],) * 2))
    decoder = UrbiDecoder()
    decoder.feed(bytes(out.data))
    return list(decoder.messages())


def test_emulator_frame_sends_the_bytes_camera_val_sent() -> None:
    streamed = _kernel_run(b"C: loop {C: camera.val; noop},\n", 30)
    images = {m.time_ms: m.data for m in streamed if isinstance(m, ImageMessage)}
    wanted = [4, 5, 11, 20, 21, 22]
    fetched = _kernel_run(b"C: loop {C: emulator.expose(); noop},\n", 30, wanted)
    taken = [m for m in fetched if isinstance(m, NumberMessage) and m.tag == "C"]
    assert [int(m.value) for m in taken] == [m.time_ms for m in taken]  # the time of each
    assert sorted(images) == [m.time_ms for m in taken]  # taken when camera.val was read
    replies = {int(m.tag[1:]): m for m in fetched if isinstance(m, ImageMessage)}
    assert sorted(replies) == [32 * (i + 1) for i in wanted]
    for ms, msg in replies.items():
        assert msg.data == images[ms], f"frame at {ms} ms"
        assert msg.time_ms == ms + 64  # sent two cycles later, stamped when sent


def test_a_frame_no_longer_held_is_refused_with_the_times_kept() -> None:
    world = World(seed=3)
    kernel = Kernel(world, lockstep=True, battery_monitor=False)
    out = Recorder()
    session = kernel.connect(out)
    kernel.receive(session, b"C: loop {C: emulator.expose(); noop},\n")
    for _ in range(12):
        kernel.cycle()
    first = 32  # the first cycle's time, long dropped (8 frames are kept)
    del out.data[:]
    kernel.receive(
        session, b"F: emulator.frame(%d); G: emulator.frame(1.5); H: emulator.frame(1e400);\n"
        % first
    )
    decoder = UrbiDecoder()
    decoder.feed(bytes(out.data))
    errors = [m for m in decoder.messages() if isinstance(m, ErrorMessage)]
    assert [m.tag for m in errors] == ["F", "G", "H"]
    assert re.search(r"no frame taken at 32 ms \(kept: (\d+, ){7}\d+\)", errors[0].text)
    assert "no frame taken at 1.5 ms" in errors[1].text
    assert "no frame taken at inf ms" in errors[2].text  # not an internal error

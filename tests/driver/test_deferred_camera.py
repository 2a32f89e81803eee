"""Perception.defer_camera: frames decoded only when an observation's ball or camera age is read,
with every value what update_camera would have given (corrupt frames included)."""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import pickle
import random
import threading

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from aibo_driver.perception import perceiver
from aibo_driver.perception.perceiver import Observation, Perception, PerceptionError
from aibo_driver.types import CameraFrame
from tests.driver.test_perception import jpeg_frame, scene, sensors

CORRUPT = b"\xff\xd8 not really a jpeg"


def _frame(kind: int, t: float) -> CameraFrame:
    """kind 0: no ball, 1..3: a ball somewhere, 4: a frame that does not decode."""
    if kind == 4:
        return CameraFrame(t, 0, 208, 160, "jpeg", CORRUPT)
    if kind == 0:
        return jpeg_frame(scene((0, 0), 0), t)
    return jpeg_frame(scene((40 * kind, 30 + 20 * kind), 8 + 6 * kind), t)


def _vector(obs: Observation) -> np.ndarray:
    return obs.to_vector(np.float64)


def _same(a: Observation, b: Observation) -> bool:
    return np.array_equal(_vector(a), _vector(b), equal_nan=True) and repr(a) == repr(b)


_FRAMES = {k: _frame(k, 0.0) for k in range(5)}  # encoded once; retimed per step


@settings(max_examples=60, deadline=None)
@given(
    st.lists(st.tuples(st.integers(0, 4), st.booleans(), st.booleans(), st.booleans()),
             min_size=1, max_size=40),
    st.randoms(use_true_random=False),
)
def test_deferred_observations_read_in_any_order_equal_the_eager_ones(steps, rng) -> None:
    """Each step: maybe a new frame (any kind, a corrupt one too), then an observation, maybe
    read at once; the others are read late, in a random order, some never."""
    eager, lazy = Perception(), Perception()
    eager_errors: list[str] = []
    lazy_errors: list[str] = []
    pairs = []
    for i, (kind, new_frame, head_down, read_now) in enumerate(steps):
        t = 0.032 * (i + 1)
        pose = sensors(t, neck=-1.2 if head_down else 0.0)
        for p in (eager, lazy):
            p.update_sensors(pose)
        if new_frame:
            frame = dataclasses.replace(_FRAMES[kind], robot_time=t)
            try:
                eager.update_camera(frame)
            except PerceptionError as err:
                eager_errors.append(str(err))
            lazy.defer_camera(frame, lambda err: lazy_errors.append(str(err)))
        pairs.append((eager.observation(), lazy.observation()))
        if read_now:
            assert _same(*pairs[-1])
    order = list(range(len(pairs)))
    rng.shuffle(order)
    for i in order[: rng.randint(0, len(order))]:
        assert _same(pairs[i][0], pairs[i][1])
    for a, b in pairs:  # the rest, and each read again
        assert _same(a, b)
        assert a.ball == b.ball
    assert set(lazy_errors) <= set(eager_errors)


def test_a_frame_is_decoded_only_when_its_ball_is_read(monkeypatch) -> None:
    calls = []
    segment = Perception._segment

    def counting(self, frame):
        calls.append(frame.robot_time)
        return segment(self, frame)

    monkeypatch.setattr(Perception, "_segment", counting)
    p = Perception()
    observations = []
    for i in range(5):
        t = 0.032 * (i + 1)
        p.update_sensors(sensors(t))
        p.defer_camera(_frame(2, t))
        observations.append(p.observation())
    assert calls == []
    assert observations[-1].ball.visible
    assert calls == [0.032 * 5]  # the newest frame only
    assert observations[1].camera_age == 0.0  # an older one: its own frame
    assert calls == [0.032 * 5, 0.032 * 2]


def test_a_corrupt_frame_is_reported_when_read_and_the_last_good_one_stands() -> None:
    reported: list[PerceptionError] = []
    p, eager = Perception(), Perception()
    for i, kind in enumerate((2, 4, 4)):
        t = 0.032 * (i + 1)
        for q in (p, eager):
            q.update_sensors(sensors(t))
        p.defer_camera(_frame(kind, t), reported.append)
        with contextlib.suppress(PerceptionError):
            eager.update_camera(_frame(kind, t))
    obs = p.observation()
    assert reported == []
    assert obs.ball == eager.observation().ball and obs.ball.visible
    assert len(reported) == 2  # both corrupt frames were tried, newest first
    assert obs.camera_age == 0.064  # the good frame's time


def test_a_superseded_corrupt_frame_that_nobody_read_is_never_decoded() -> None:
    reported: list[PerceptionError] = []
    p = Perception()
    for i, kind in enumerate((4, 1)):
        t = 0.032 * (i + 1)
        p.update_sensors(sensors(t))
        p.defer_camera(_frame(kind, t), reported.append)
        p.observation()
    assert p.observation().ball.visible
    assert reported == []


def test_a_frame_newer_than_the_other_streams_is_decoded_for_robot_time() -> None:
    p, eager = Perception(), Perception()
    for q in (p, eager):
        q.update_sensors(sensors(1.0))
    p.defer_camera(_frame(4, 2.0))  # robot_time hangs on whether it decodes: it does not
    with contextlib.suppress(PerceptionError):
        eager.update_camera(_frame(4, 2.0))
    obs = p.observation()
    assert obs.robot_time == eager.observation().robot_time == 1.0
    assert p._camera_view is None  # decoded while observing
    p.defer_camera(_frame(1, 3.0))
    assert p.observation().robot_time == 3.0


def test_the_frames_kept_are_bounded(monkeypatch) -> None:
    monkeypatch.setattr(perceiver, "_DEFER_MAX", 4)
    p = Perception()
    p.update_sensors(sensors(100.0))
    for i in range(9):
        p.defer_camera(_frame(1, 0.032 * (i + 1)))
        view = p._camera_view
        assert view is None or view.depth <= 4
    assert p.observation().camera_age == 100.0 - 0.032 * 9


def test_an_unread_deferred_observation_copies_pickles_and_compares_as_a_plain_one() -> None:
    def build(defer: bool) -> Observation:
        p = Perception()
        p.update_sensors(sensors(0.5))
        frame = _frame(3, 0.5)
        if defer:
            p.defer_camera(frame)
        else:
            p.update_camera(frame)
        return p.observation()

    eager = build(False)
    for make in (
        lambda o: pickle.loads(pickle.dumps(o)),
        copy.copy,
        copy.deepcopy,
        lambda o: dataclasses.replace(o, clap=o.clap),
        lambda o: o,
    ):
        lazy = build(True)
        assert _same(make(lazy), eager)  # what == says, but for NaN (the audio is unset)
        assert make(build(True)).ball == eager.ball
    lazy = build(True)
    assert Observation.from_vector(lazy.to_vector(np.float64)).ball == eager.ball
    assert repr(dataclasses.astuple(build(True))) == repr(dataclasses.astuple(eager))


def test_deferred_frames_read_from_threads_at_once_give_one_answer() -> None:
    p = Perception()
    observations = []
    for i in range(24):
        t = 0.032 * (i + 1)
        p.update_sensors(sensors(t))
        p.defer_camera(_frame(random.Random(i).choice((0, 1, 2, 3, 4)), t))
        observations.append(p.observation())
    balls: list[list] = [[] for _ in range(4)]
    barrier = threading.Barrier(4)

    def read(k: int) -> None:
        barrier.wait()
        balls[k] = [o.ball for o in (observations if k % 2 else observations[::-1])]

    threads = [threading.Thread(target=read, args=(k,)) for k in range(4)]
    for th in threads:
        th.start()
    for th in threads:
        th.join(10)
    assert balls[0][::-1] == balls[1] == balls[2][::-1] == balls[3]

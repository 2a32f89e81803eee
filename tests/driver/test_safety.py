"""Safety rules: limits, e-stop latch, rate limit, walk expiry and reconnect backoff."""

import math

import numpy as np
import pytest

from aibo_driver.errors import EStopActive, InvalidCommand, RetryableError, RobotBusy
from aibo_driver.safety import (
    Backoff,
    RateLimiter,
    Safety,
    WalkDeadman,
    check_sound,
    clamp_joints,
    clamp_led,
)
from protocols import ers7


def test_joint_targets_are_clamped_to_the_body_model_limits():
    lo, hi = ers7.joint("headPan").limit
    out = clamp_joints({"headPan": 10.0, "headTilt": -10.0, "neck": -0.2})
    assert out["headPan"] == hi
    assert out["headTilt"] == ers7.joint("headTilt").limit[0]
    assert out["neck"] == pytest.approx(-0.2)
    assert lo < 0 < hi


def test_every_joint_clamps_inside_its_ini_range():
    for joint in ers7.JOINTS:
        for value in (-100.0, 100.0):
            clamped = clamp_joints({joint.name: value})[joint.name]
            lo, hi = joint.range
            assert lo - 1e-9 <= clamped <= hi + 1e-9


def test_ears_are_on_off():
    assert clamp_joints({"earL": 0.7, "earR": 0.2}) == {"earL": 1.0, "earR": 0.0}


@pytest.mark.parametrize(
    "targets", [{"tail": 0.1}, {"headPan": math.nan}, {"headPan": "left"}, {}, [("headPan", 1)]]
)
def test_bad_joint_targets_are_refused_with_a_typed_error(targets):
    with pytest.raises(InvalidCommand):
        clamp_joints(targets)


def test_leds_clamp_and_on_off_leds_round():
    assert clamp_led("ledF1", 1.7) == 1.0
    assert clamp_led("ledF1", 0.25) == 0.25
    assert clamp_led("modeR", 0.7) == 1.0
    with pytest.raises(InvalidCommand):
        clamp_led("headPan", 1.0)
    with pytest.raises(InvalidCommand):
        clamp_led("ledZ9", 1.0)


def test_estop_latches_until_released_and_forgets_the_walk():
    safety = Safety()
    safety.admit("walk", 0.0)
    safety.deadman.command(0.1, 0.0, 0.0)
    safety.latch_estop()
    assert not safety.deadman.walking
    for _ in range(3):
        with pytest.raises(EStopActive, match="release_estop"):
            safety.admit("walk", 1.0)
    safety.admit("set_led", 1.0, motion=False)  # non-motion commands still pass
    safety.estop.release()
    safety.admit("walk", 2.0)


def test_rate_limiter_refuses_bursts_and_refills_with_time():
    limiter = RateLimiter(rate=10.0, burst=3)
    for _ in range(3):
        limiter.take(0.0)
    with pytest.raises(RobotBusy) as info:
        limiter.take(0.0)
    assert isinstance(info.value, RetryableError)
    limiter.take(0.1)  # 0.1 s at 10/s refills one token
    with pytest.raises(RobotBusy):
        limiter.take(0.1)
    for _ in range(3):
        limiter.take(10.0)  # refills to the burst, no more


def test_walk_starts_with_a_robot_side_bound_equal_to_the_expiry():
    dm = WalkDeadman(expiry=0.5)
    action = dm.command(0.1, 0.0, now=10.0)
    assert (action.kind, action.forward, action.duration) == ("start", 0.1, 0.5)
    assert dm.robot_until == 10.5 and dm.until == 10.5


def test_renewals_extend_the_deadline_without_resending():
    dm = WalkDeadman(expiry=0.5, lead=0.15)
    dm.command(0.1, 0.0, now=0.0)
    assert dm.command(0.1, 0.0, now=0.1).kind == "none"
    assert dm.until == pytest.approx(0.6)
    assert dm.poll(0.2).kind == "none"  # robot-side bound (0.5) is not near yet
    assert dm.next_wakeup() == pytest.approx(0.35)
    renew = dm.poll(0.36)
    assert renew.kind == "renew" and renew.duration == pytest.approx(0.24)
    assert dm.robot_until == pytest.approx(0.6)  # never past the brain's deadline


def test_walk_expires_after_the_last_command():
    dm = WalkDeadman(expiry=0.5)
    dm.command(0.1, 0.2, now=0.0)
    dm.command(0.1, 0.2, now=0.3)
    assert dm.poll(0.7).kind == "renew"
    assert dm.poll(0.79).kind == "none"
    assert dm.poll(0.8).kind == "stop"
    assert not dm.walking and dm.poll(1.0).kind == "none"


def test_new_speeds_restart_and_zero_speed_stops():
    dm = WalkDeadman(expiry=0.5)
    dm.command(0.1, 0.0, now=0.0)
    assert dm.command(0.05, 0.0, now=0.1).kind == "start"
    assert dm.command(0.0, 0.0, now=0.2).kind == "stop"
    assert dm.command(0.0, 0.0, now=0.3).kind == "none"  # already stopped: nothing to send


def test_lockstep_poll_looks_ahead_over_the_coming_advance():
    dm = WalkDeadman(expiry=0.5, lead=0.15)
    dm.command(0.1, 0.0, now=0.0)
    dm.command(0.1, 0.0, now=0.2)
    assert dm.poll(0.19, horizon=0.032).kind == "none"
    assert dm.poll(0.32, horizon=0.032).kind == "renew"


def test_clear_forgets_the_walk_for_good():
    dm = WalkDeadman(expiry=0.5)
    dm.command(0.1, 0.0, now=0.0)
    dm.clear()
    assert dm.next_wakeup() is None and dm.poll(0.4).kind == "none"


def test_backoff_doubles_to_a_cap_and_resets():
    backoff = Backoff(first=0.1, cap=1.0, seed=1)
    delays = [backoff.next_delay() for _ in range(6)]
    assert delays[0] == pytest.approx(0.1, rel=0.11)
    assert delays[3] == pytest.approx(0.8, rel=0.11)
    assert all(d <= 1.1 for d in delays) and delays[-1] >= 0.9
    backoff.reset()
    assert backoff.next_delay() == pytest.approx(0.1, rel=0.11)


def test_play_sound_input_is_checked_before_anything_is_sent() -> None:
    tone = np.zeros(160, np.int16)
    assert check_sound(tone, 16000) is tone
    assert check_sound(tone.reshape(-1, 1), 16000).shape == (160,)  # (n, 1) is mono
    for bad, rate in ((tone.astype(np.float32), 16000), ([0, 1], 16000),
                      (np.zeros((160, 2), np.int16), 16000), (np.zeros(0, np.int16), 16000),
                      (tone, 0), (tone, 16000.0)):
        with pytest.raises(InvalidCommand):
            check_sound(bad, rate)

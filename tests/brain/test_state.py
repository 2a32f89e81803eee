"""The play room abstraction of Fig. 4 on hand-built observation sequences: first-time flags,
capture-unsure after the check timeout, the salient events, and the memory of the sound leg."""

from __future__ import annotations

import math

import pytest

from aibo_driver.perception.perceiver import BallObservation, Observation, SoundLevel
from brain.aibo.state import (
    ALL_STATES,
    ARRIVE_AT_SOUND,
    BALL_STATUSES,
    DESTINATIONS,
    EVENTS,
    NearnessThresholds,
    StateTracker,
    ball_pixels,
    sound_level_db,
)
from brain.core.models import decode_state, encode_state
from protocols import ers7
from protocols.errors import BadArgument

QUIET = -70.0


def obs(
    t: float,
    pixels: float = 0.0,
    pitch: float = -0.45,
    tone_db: float = QUIET,
    whistle_db: float = QUIET,
) -> Observation:
    """An observation at robot time ``t``: a ball of ``pixels`` pink pixels (0: none), the head
    pitched to ``pitch``, and the tone / whistle at these levels in both ears."""
    visible = pixels > 0
    ball = BallObservation(
        pink_pixels=int(pixels), pink_pixels_208=float(pixels),
        pink_fraction=pixels / 33280, visible=visible,
        x=0.0 if visible else math.nan, y=0.2 if visible else math.nan,
        head_down=pitch <= -1.0, between_forelimbs=False,
    )
    joints = dict.fromkeys(ers7.URBI_JOINT_ORDER, 0.0)
    joints["neck"] = pitch
    return Observation(
        robot_time=t, camera_age=0.0, audio_age=0.0, sensors_age=0.0, ball=ball,
        tone=SoundLevel(tone_db, tone_db, 0.0), whistle=SoundLevel(whistle_db, whistle_db, 0.0),
        broadband=SoundLevel(QUIET, QUIET, 0.0), clap=False, clap_direction=0.0,
        touch={}, back_pat=False, buttons={}, distances={}, accel={}, joints=joints,
    )


@pytest.fixture
def tracker() -> StateTracker:
    th = NearnessThresholds(ball_pixels=2000.0, sound_db=-25.0, experimenter_db=-20.0)
    return StateTracker(th, check_timeout=5.0)


def test_the_state_space_is_fig4s_6_by_5_and_survives_json() -> None:
    assert len(BALL_STATUSES) == 6 and len(DESTINATIONS) == 5
    assert len(set(ALL_STATES)) == 30
    for s in ALL_STATES:  # the options file stores states; they must come back equal
        assert decode_state(encode_state(s)) == s


def test_ball_status_from_vision(tracker: StateTracker) -> None:
    assert tracker.reset(obs(0.0)).state == ("lost", "near_no_destination")
    assert tracker.update(obs(1.0, pixels=300)).state[0] == "visible"
    assert tracker.update(obs(2.0, pixels=2500)).state[0] == "near"
    assert tracker.update(obs(3.0, pixels=0)).state[0] == "lost"


def test_capture_is_first_time_once_then_captured(tracker: StateTracker) -> None:
    tracker.reset(obs(0.0, pixels=2500))
    first = tracker.update(obs(1.0, pitch=-1.25), check=True)
    assert first.state == ("captured_first_time", "near_no_destination")
    assert first.events == {"acquire_ball"}
    again = tracker.update(obs(2.0, pitch=-1.25), check=True)
    assert again.state[0] == "captured" and not again.events


def test_capture_becomes_unsure_after_the_check_timeout(tracker: StateTracker) -> None:
    tracker.reset(obs(0.0))
    tracker.update(obs(1.0, pitch=-1.25), check=True)
    assert tracker.update(obs(5.9)).state[0] == "captured"  # 4.9 s since the check
    unsure = tracker.update(obs(6.5))  # 5.5 s > the 5 s timeout
    assert unsure.state[0] == "capture_unsure" and not unsure.events
    # A check that finds the ball makes it captured again, not a new acquisition.
    confirmed = tracker.update(obs(7.0, pitch=-1.25), check=True)
    assert confirmed.state[0] == "captured" and not confirmed.events
    assert tracker.update(obs(11.9)).state[0] == "captured"  # the timer restarted at 7.0


def test_a_failed_check_loses_a_held_ball_but_not_a_seen_one(tracker: StateTracker) -> None:
    tracker.reset(obs(0.0))
    tracker.update(obs(1.0, pitch=-1.25), check=True)
    assert tracker.update(obs(2.0, pitch=-1.25), check=False).state[0] == "lost"
    tracker.update(obs(3.0, pixels=2500))
    # The look went to the fore limbs: it says nothing about the ball seen ahead before it.
    assert tracker.update(obs(4.0, pitch=-1.25), check=False).state[0] == "near"
    recaptured = tracker.update(obs(5.0, pitch=-1.25), check=True)
    assert recaptured.state[0] == "captured_first_time" and recaptured.events == {"acquire_ball"}


def test_a_ball_seen_ahead_with_the_head_up_is_not_held(tracker: StateTracker) -> None:
    tracker.reset(obs(0.0))
    tracker.update(obs(1.0, pitch=-1.25), check=True)
    # Head still down (a check pose): a big pink blob is the held ball itself.
    assert tracker.update(obs(1.5, pixels=30000, pitch=-1.25)).state[0] == "captured"
    # Head up and the ball ahead: it rolled away.
    assert tracker.update(obs(2.0, pixels=800, pitch=-0.45)).state[0] == "visible"


def test_near_sound_first_time_marks_the_arrival_only(tracker: StateTracker) -> None:
    tracker.reset(obs(0.0))
    arrive = tracker.update(obs(1.0, tone_db=-24.0))
    assert arrive.state == ("lost", "near_sound_first_time")
    assert arrive.events == {"arrive_at_sound"}
    stay = tracker.update(obs(2.0, tone_db=-23.0))
    assert stay.state == ("lost", "near_sound") and not stay.events
    assert tracker.update(obs(3.0, tone_db=-40.0)).state[1] == "near_no_destination"
    assert tracker.update(obs(4.0, tone_db=-24.0)).events == {"arrive_at_sound"}


def test_near_sound_holds_until_the_level_falls_well_below_the_threshold(
    tracker: StateTracker,
) -> None:
    # Turning in place near the speaker moves the louder ear's level by a few dB: that is no
    # new arrival (threshold -25 dB, hysteresis 3 dB).
    tracker.reset(obs(0.0))
    assert ARRIVE_AT_SOUND in tracker.update(obs(1.0, tone_db=-24.0)).events
    for t, level in ((2.0, -26.5), (3.0, -24.5), (4.0, -27.9)):
        tr = tracker.update(obs(t, tone_db=level))
        assert tr.state[1] == "near_sound" and not tr.events
    assert tracker.update(obs(5.0, tone_db=-28.5)).state[1] == "near_no_destination"
    # Away from it, the full threshold applies again.
    assert tracker.update(obs(6.0, tone_db=-26.0)).state[1] == "near_no_destination"
    assert ARRIVE_AT_SOUND in tracker.update(obs(7.0, tone_db=-25.0)).events


def test_taking_the_ball_to_sound_is_remembered_until_the_reset(tracker: StateTracker) -> None:
    tracker.reset(obs(0.0))
    tracker.update(obs(1.0, pitch=-1.25), check=True)
    tracker.update(obs(2.0))
    arrive = tracker.update(obs(3.0, tone_db=-24.0))
    assert arrive.state == ("captured", "ball_taken_to_sound")
    assert arrive.events == {"arrive_at_sound_with_ball"}
    # The experimenter does not undo the first leg when the ball is lost on the way, so the
    # robot remembers it: leaving, losing the ball and coming back are no new arrival.
    leave = tracker.update(obs(4.0, tone_db=-40.0))
    assert leave.state == ("captured", "ball_taken_to_sound") and not leave.events
    lost = tracker.update(obs(5.0, pitch=-1.25), check=False)
    assert lost.state == ("lost", "ball_taken_to_sound") and not lost.events
    assert not tracker.update(obs(6.0, tone_db=-24.0)).events
    at_experimenter = tracker.update(obs(7.0), at_experimenter=True)
    assert at_experimenter.state[1] == "near_experimenter"
    assert tracker.update(obs(8.0)).state[1] == "ball_taken_to_sound"
    assert tracker.reset(obs(9.0)).state == ("lost", "near_no_destination")
    assert not tracker.sound_done


def test_a_trip_without_a_pat_is_forgotten_after_the_trip_timeout() -> None:
    th = NearnessThresholds(ball_pixels=2000.0, sound_db=-25.0, experimenter_db=-20.0)
    tracker = StateTracker(th, check_timeout=5.0, trip_timeout=30.0)
    tracker.reset(obs(0.0))
    tracker.update(obs(1.0, pitch=-1.25), check=True)
    assert tracker.update(obs(2.0, tone_db=-24.0)).state[1] == "ball_taken_to_sound"
    assert tracker.update(obs(31.0)).state[1] == "ball_taken_to_sound"
    # No pat 30 s after the sound leg: the experimenter did not count it; start over.
    assert tracker.update(obs(33.0)).state[1] == "near_no_destination"
    assert not tracker.sound_done


def test_the_sound_leg_needs_the_threshold_not_the_hysteresis_margin(
    tracker: StateTracker,
) -> None:
    tracker.reset(obs(0.0))
    assert tracker.update(obs(1.0, tone_db=-24.0)).state[1] == "near_sound_first_time"
    tracker.update(obs(2.0, pitch=-1.25, tone_db=-26.5), check=True)  # still near, by margin
    assert tracker.state == ("captured_first_time", "near_sound") and not tracker.sound_done
    assert tracker.update(obs(3.0, tone_db=-24.9)).state[1] == "ball_taken_to_sound"


def test_arriving_unsure_then_checking_counts_as_arriving_with_the_ball(
    tracker: StateTracker,
) -> None:
    tracker.reset(obs(0.0))
    tracker.update(obs(1.0, pitch=-1.25), check=True)
    at_sound = tracker.update(obs(9.0, tone_db=-24.0))  # 8 s unchecked: unsure
    assert at_sound.state == ("capture_unsure", "near_sound_first_time")
    assert at_sound.events == {"arrive_at_sound"}
    checked = tracker.update(obs(10.0, pitch=-1.25, tone_db=-24.0), check=True)
    assert checked.state == ("captured", "ball_taken_to_sound")
    assert checked.events == {"arrive_at_sound_with_ball"}


def test_the_thresholds_are_read_live(tracker: StateTracker) -> None:
    tracker.reset(obs(0.0))
    assert tracker.update(obs(1.0, pixels=1500)).state[0] == "visible"
    tracker.thresholds.ball_pixels = 1000.0  # a hill-climber moved it
    assert tracker.update(obs(2.0, pixels=1500)).state[0] == "near"


def test_the_salient_events_are_fig4s_bold_values() -> None:
    assert EVENTS == ("acquire_ball", "arrive_at_sound", "arrive_at_sound_with_ball")


def test_helpers_and_bad_parameters() -> None:
    assert sound_level_db(SoundLevel()) == -math.inf
    assert sound_level_db(SoundLevel(-30.0, -20.0, 0.0)) == -20.0
    assert ball_pixels(obs(0.0, pixels=0)) == 0.0
    with pytest.raises(BadArgument, match="ball_pixels"):
        NearnessThresholds(ball_pixels=0.0)
    with pytest.raises(BadArgument, match="sound_db"):
        NearnessThresholds(sound_db=math.nan)
    with pytest.raises(BadArgument, match="check_timeout"):
        StateTracker(check_timeout=0.0)

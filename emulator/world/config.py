"""The play room's constants: the lighting and every physical number of the room and the robot
(:class:`RoomConfig`), the one place the emulator's world reads them from. The walk's maxima
default to the body model's (:data:`protocols.ers7.WALK`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from emulator.errors import ConfigError
from protocols import ers7

__all__ = ["Lighting", "RoomConfig", "Vec3"]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Lighting:
    """How the room is lit, as the camera sees it."""

    gain: float  # brightness multiplier on every surface
    saturation: float  # 1 = full colour, 0 = grey (dim light washes colours out)
    noise: float  # sensor noise, standard deviation in 8-bit units per channel


@dataclass(frozen=True)
class RoomConfig:
    """Every physical constant of the emulated room, in SI units. Override any with keywords.

    Raises :class:`~emulator.errors.ConfigError` (a ``ValueError``) for a room the robot cannot
    live in (too small, a start outside it, a tone outside the mic's band, no lights).
    """

    # --- the room: the paper's 4 ft x 4 ft play pen with low walls
    size: float = 1.22
    wall_height: float = 0.30

    # --- the ERS-7 body (approximate: Tekkotsu's ERS-7 kinematics for the head chain, trunk sizes
    # from the 180 x 319 mm outline; body frame, metres)
    body_front: float = 0.13  # chest and fore paws; a captured ball rests against it
    body_rear: float = -0.13
    body_half_width: float = 0.08
    nose_reach: float = 0.20  # head tip ahead of the trunk centre, for wall bumps
    stand_height: float = 0.11  # trunk centre above the floor, standing
    sit_height: float = 0.085
    sit_pitch: float = 0.45  # nose up when sitting (rad)
    neck_base: Vec3 = (0.0675, 0.0, 0.0195)  # neck tilt joint
    neck_length: float = 0.080  # neck tilt -> pan/nod joints
    camera_offset: Vec3 = (0.0811, 0.0, -0.0146)  # in the head (nod) frame
    ear_offset: Vec3 = (-0.01, 0.045, 0.03)  # left ear in the head frame; the right one is mirrored
    chest_ir_offset: Vec3 = (0.11, 0.0, -0.02)
    chest_ir_pitch: float = -0.35  # the chest IR looks forward and down
    own_speaker_offset: Vec3 = (0.10, 0.0, -0.03)  # the robot's loudspeaker, body frame
    walk_bob: float = 0.004  # trunk bob amplitude while walking (m), twice per step

    # --- walking: the ERS-7 walk model (ers7.WALK); fields so that tests can change them
    walk_max_forward: float = ers7.WALK.max_forward
    walk_max_backward: float = ers7.WALK.max_backward
    turn_max: float = ers7.WALK.max_turn
    walk_min_period: float = ers7.WALK.min_period

    # --- the pink ball (the Aibo toy ball is about 8 cm across)
    ball_radius: float = 0.04
    ball_deceleration: float = 0.20  # rolling friction on the floor, m/s^2
    ball_max_speed: float = 1.5
    ball_wall_restitution: float = 0.6
    push_restitution: float = 0.5  # a bump sends the ball off at (1 + e) x the closing speed...
    push_spread: float = 1.0  # ...plus a random sideways kick of this many times the closing speed
    mouth_half_width: float = 0.04  # caught only if it meets the chest this centred (between paws)
    capture_soft_speed: float = (
        0.05  # closing speed (m/s) below which a centred ball is always caught
    )
    capture_hard_speed: float = (
        0.12  # ... and above which it is caught with the minimum probability
    )
    capture_min_probability: float = 0.05
    # a captured ball rolls out at rate (1/s) x (speed / max speed)^2, summed over walk and turn
    loss_rate_walk: float = 0.3
    loss_rate_turn: float = 0.6
    loss_rate_backward: float = 4.0  # walking backwards leaves the ball behind almost at once
    recapture_delay: float = 0.5  # s after a loss before the same ball can be caught again

    # --- where things are (world frame)
    robot_start: Vec3 = (0.30, 0.30, math.pi / 4)  # x, y, heading
    ball_start: tuple[float, float] = (0.70, 0.60)
    reset_noise: float = 0.05  # m, standard deviation of the experimenter's placement
    reset_heading_noise: float = 0.3  # rad
    speaker_position: tuple[float, float] = (0.15, 1.07)  # tone speaker box centre, on the floor
    speaker_size: Vec3 = (0.12, 0.10, 0.18)  # x, y, z extents
    experimenter_position: tuple[float, float] = (1.47, 0.30)  # outside the east wall
    experimenter_radius: float = 0.18
    experimenter_height: float = 1.75
    near_distance: float = (
        0.20  # front of the robot within this of the speaker / experimenter's spot
    )

    # --- sound (amplitudes in int16 LSB at 1 m)
    tone_hz: float = 2000.0
    tone_level: float = 1200.0
    clap_level: float = 9000.0
    whistle_level: float = 2500.0
    whistle_band: tuple[float, float] = (2800.0, 3600.0)
    own_speaker_level: float = 0.03  # fraction of the played samples heard at 1 m
    mic_noise: float = 40.0  # background noise, standard deviation
    motor_noise: float = 150.0  # extra noise at full walking/turning speed
    wall_reflectance: float = 0.3  # amplitude of one echo per wall (image source)
    ear_directivity: float = 0.65  # ear gain = d + (1 - d) cos(angle to the ear's axis)
    speed_of_sound: float = 343.0

    # --- the experimenter's script
    clap_interval: float = 30.0  # mean s between random claps (Poisson); math.inf: none
    whistle_interval: float = 45.0
    # Once the ball has been to the sound the experimenter calls the robot over, clapping at
    # this mean interval instead of clap_interval until the pat (math.inf: no calling).
    call_interval: float = 3.0
    pat_duration: float = 1.0
    # A ball lying still this long wedged where the robot cannot reach it (a corner, or between
    # the speaker box and a wall) the experimenter picks up and puts down this far toward the
    # middle of the room (math.inf: never). A lab protocol, like the reset after a pat; it
    # changes no physics.
    free_ball_after: float = 30.0
    free_ball_distance: float = 0.3

    # --- battery (fraction per second)
    battery_start: float = 1.0
    battery_idle_drain: float = 1.0 / 7200.0
    battery_walk_drain: float = 1.0 / 3000.0

    # --- light
    lights: dict[str, Lighting] = field(
        default_factory=lambda: {
            "bright": Lighting(gain=1.0, saturation=1.0, noise=3.0),
            "dim": Lighting(gain=0.6, saturation=0.7, noise=7.0),
        }
    )

    def __post_init__(self) -> None:
        try:
            self._check()
        except ConfigError:
            raise
        except (TypeError, ValueError, IndexError, AttributeError) as err:
            raise ConfigError(f"RoomConfig has a value of the wrong type or shape: {err}") from None

    def _check(self) -> None:
        if not self.size > 2 * self.nose_reach:
            raise ConfigError(f"room size {self.size} m is too small for the robot")
        for name in ("robot_start", "ball_start", "speaker_position"):
            x, y = getattr(self, name)[:2]
            if not (0.0 < x < self.size and 0.0 < y < self.size):
                raise ConfigError(f"{name} {getattr(self, name)} is outside the room")
        if not 0.0 < self.tone_hz < 8000.0:
            raise ConfigError(f"tone_hz {self.tone_hz} must be within the 16 kHz mic's band")
        if not self.lights:
            raise ConfigError("at least one lighting preset is needed")
        if not (self.free_ball_after > 0.0 and self.free_ball_distance > 0.0):
            raise ConfigError(f"free_ball_after ({self.free_ball_after} s) and free_ball_distance "
                              f"({self.free_ball_distance} m) must be > 0")

    @property
    def capture_offset(self) -> float:
        """Body-frame x of a captured ball's centre."""
        return self.body_front + self.ball_radius


# ------------------------------------------------------------------------------------------------
# Pose maths

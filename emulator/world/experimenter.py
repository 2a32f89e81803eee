"""The experimenter's script: random claps and whistles, and the reward ritual of the paper's task.

The task (paper §IV): bring the ball to the sound, then to the experimenter, in sequence. The
experimenter watches for the robot arriving near the speaker with the ball captured, and after that
for it arriving near them (the spot by the east wall closest to where they stand) with the ball
captured. Losing and re-capturing the ball in between does not undo the first step; after it they
call the robot over, clapping every few seconds (``call_interval``). On success they
pat the robot's back for :attr:`RoomConfig.pat_duration` seconds, holding it still, then put robot
and ball back near their start positions (with some noise) and the sequence starts over. A ball
wedged out of the robot's reach for :attr:`RoomConfig.free_ball_after` seconds they put back
into the room.
"""

from __future__ import annotations

import math

import numpy as np

from emulator.world.audio import RATE, Clip, Soundscape, clap, whistle
from emulator.world.config import RoomConfig
from emulator.world.room import Room

__all__ = ["Experimenter"]


class Experimenter:
    """Stepped with the room; returns ``(name, detail)`` events."""

    def __init__(self, cfg: RoomConfig, rng: np.random.Generator, sound: Soundscape) -> None:
        self._cfg = cfg
        self._rng = rng
        self._sound = sound
        ex, ey = cfg.experimenter_position
        self._hands = (ex, ey, 1.0)
        self._mouth = (ex, ey, 1.6)
        self._next_clap = self._after(0.0, cfg.clap_interval)
        self._next_whistle = self._after(0.0, cfg.whistle_interval)
        self.ball_was_at_sound = False  # the first half of the task is done
        self._near_sound = False
        self._near_me = False
        self._pat_until: float | None = None
        self._wedged_since: float | None = None

    def patting(self, t: float) -> bool:
        """True while the experimenter's hand is on the robot's back (and holds it still)."""
        return self._pat_until is not None and t < self._pat_until

    def step(self, t: float, room: Room) -> list[tuple[str, str]]:
        events: list[tuple[str, str]] = []
        if t >= self._next_clap or t >= self._next_whistle:
            self._make_noises(t, events)
        if self._pat_until is not None:
            if t >= self._pat_until:
                self._pat_until = None
                room.reset()
                self.ball_was_at_sound = False
                self._next_clap = self._after(t, self._cfg.clap_interval)
                self._near_sound, self._near_me = room.nearness()
                events.append(
                    (
                        "reset",
                        f"robot ({room.x:.2f}, {room.y:.2f}) "
                        f"ball ({room.ball_x:.2f}, {room.ball_y:.2f})",
                    )
                )
            return events

        self._free_ball(t, room, events)
        ball = "ball" if room.captured else "no ball"
        near_sound, near_me = room.nearness()
        if near_sound and not self._near_sound:
            events.append(("at_sound", ball))
        if near_me and not self._near_me:
            events.append(("at_experimenter", ball))
        self._near_sound, self._near_me = near_sound, near_me

        if near_sound and room.captured and not self.ball_was_at_sound:
            self.ball_was_at_sound = True
            # Now they call the robot over: the next clap comes soon.
            self._next_clap = min(self._next_clap, self._after(t, self._cfg.call_interval))
            events.append(("ball_to_sound", ""))
        if near_me and room.captured and self.ball_was_at_sound:
            self._pat_until = t + self._cfg.pat_duration
            events.append(("pat", f"{self._cfg.pat_duration:.1f} s"))
        return events

    def _free_ball(self, t: float, room: Room, events: list[tuple[str, str]]) -> None:
        """Move a ball that has lain wedged out of reach too long toward the middle."""
        still = math.hypot(room.ball_vx, room.ball_vy) < 0.01
        if not (still and room.ball_wedged()):
            self._wedged_since = None
            return
        if self._wedged_since is None:
            self._wedged_since = t
        cfg = self._cfg
        if t - self._wedged_since < cfg.free_ball_after:
            return
        middle = 0.5 * cfg.size
        dx, dy = middle - room.ball_x, middle - room.ball_y
        d = math.hypot(dx, dy)
        step = min(cfg.free_ball_distance, d)
        x, y = room.ball_x + step * dx / d, room.ball_y + step * dy / d
        if math.hypot(x - room.x, y - room.y) < cfg.nose_reach + cfg.ball_radius:
            return  # not onto the robot (nor into its mouth): wait until it is out of the way
        self._wedged_since = None
        was = f"({room.ball_x:.2f}, {room.ball_y:.2f})"
        room.place_ball(x, y)
        events.append(("ball_freed", f"from {was} to ({room.ball_x:.2f}, {room.ball_y:.2f})"))

    def _make_noises(self, t: float, events: list[tuple[str, str]]) -> None:
        cfg, rng = self._cfg, self._rng
        if t >= self._next_clap:
            samples = clap(rng, cfg.clap_level)
            self._sound.add(Clip(round(t * RATE), samples, self._hands))
            interval = cfg.call_interval if self.ball_was_at_sound else cfg.clap_interval
            self._next_clap = self._after(t, interval)
            events.append(("clap", f"{len(samples) / RATE:.2f} s"))
        if t >= self._next_whistle:
            samples = whistle(rng, cfg.whistle_level, cfg.whistle_band)
            self._sound.add(Clip(round(t * RATE), samples, self._mouth))
            self._next_whistle = self._after(t, cfg.whistle_interval)
            events.append(("whistle", f"{len(samples) / RATE:.2f} s"))

    def _after(self, t: float, mean_interval: float) -> float:
        """The next time of a Poisson process with this mean interval (inf disables it)."""
        if not math.isfinite(mean_interval):
            return math.inf
        return t + float(self._rng.exponential(mean_interval))

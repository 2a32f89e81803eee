"""A Gymnasium environment over any robot: ``AiboEnv("emulator://?lockstep=1")``.

* **Time.** Each ``step()`` lasts one ``control_period`` of robot time (default 0.096 s, three
  32 ms work cycles). On a lockstep robot the env calls ``robot.advance(control_period)``; on a
  real-time robot it sleeps to the next boundary of a fixed robot-time grid: every observation
  is taken on the grid, and a policy too slow for a boundary skips to the next one (the step
  then lasts several periods and ``info["overrun_ms"]`` says how late the action was).
* **Actions.** ``Box(-1, 1, (4,))``: ``forward``, ``turn``, ``pan``, ``tilt``. Forward and turn
  scale to the walk's top speeds (m/s, rad/s); pan and tilt map -1..+1 linearly onto the joint's
  safe range. ``tilt`` drives the ``neck`` by default: it is the ERS-7's tilt joint (Tekkotsu's
  tilt), the one that points the camera down at the fore limbs; ``tilt_joint="headTilt"`` uses the
  nod joint instead. Values outside -1..+1 are sent as they are and the Robot's safety clamps
  them (joint limits, walk speed model).
* **Observations.** ``Box(58,)`` float32 in :attr:`Observation.FIELDS` order (OBSERVATION.md),
  made finite by :func:`encode_observation`: a NaN becomes the field's "nothing there" value
  (stream ages: ``MAX_AGE``; ball x/y: 0, the centre; sound levels: the -100 dB floor; IR
  distances: the sensor's far limit; accelerometer and joints: 0) and every value is clipped to
  its bounds (ages to ``MAX_AGE``: a stream that old is stale anyway).
* **info** (robot time, in ms): ``latency_ms`` (how old the newest data in the observation is
  when the policy gets it), ``frame_age_ms`` (the camera frame's age), ``sensors_age_ms``,
  ``overrun_ms``, ``rtt_ms`` (link round trip), ``dropped_frames`` (camera frames the robot
  took in the step that the policy never saw: latest wins; for a URL with ``fps``, at that
  rate), ``audio_gaps``, ``forward``/``turn``
  (the walk the robot realises), ``robot_time`` (s) and ``steps``.
* **Reward** 0 unless ``reward_fn(observation, action, info)`` is given (e.g.
  :func:`back_pat_reward`). ``terminated`` and ``truncated`` are always False: the play room
  has no end, so bound episodes with ``gymnasium.make(ENV_ID, max_episode_steps=N)``.
* **Seeding.** ``reset(seed=...)`` seeds the env's RNG, but no reset can rewind a robot's world,
  so the env is registered (and describes itself) as nondeterministic.
* ``close()`` closes the robot if the env opened it from a URL.

The module needs the ``[gym]`` extra: importing it without gymnasium raises
:class:`~protocols.extras.MissingExtra`, which names it.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections.abc import Callable
from typing import Any, ClassVar, Literal

import numpy as np

from aibo_driver.api import RobotAPI
from aibo_driver.errors import AiboError, CorruptFrame, InvalidCommand
from aibo_driver.perception.perceiver import REFERENCE_PIXELS, Observation, PerceptionConfig
from aibo_driver.types import CameraFrame
from protocols import ers7
from protocols.extras import MissingExtra

try:
    import gymnasium
    from gymnasium import spaces
    from gymnasium.envs.registration import EnvSpec
except ModuleNotFoundError as err:  # the [gym] extra
    raise MissingExtra("gym", "gymnasium", "aibo_driver.gym") from err

__all__ = [
    "ACTION_FIELDS",
    "DEFAULT_URL",
    "ENV_ID",
    "MAX_AGE",
    "OBSERVATION_HIGH",
    "OBSERVATION_LOW",
    "AiboEnv",
    "back_pat_reward",
    "encode_observation",
    "register",
]

ENV_ID = "aibo_imrl/Aibo-v0"
DEFAULT_URL = "emulator://?lockstep=1"
ACTION_FIELDS = ("forward", "turn", "pan", "tilt")
#: Stream ages (s) are reported up to this; a stream never received reads this too.
MAX_AGE = 10.0
#: Upper bound of ``robot_time`` in the observation (s, about 116 days).
MAX_ROBOT_TIME = 1e7

RewardFn = Callable[[Observation, np.ndarray, dict[str, Any]], float]


def _rule(name: str) -> tuple[float, float, float]:
    """(low, high, value for NaN) of one observation field."""
    floor = PerceptionConfig().level_floor_db
    part, _, key = name.partition(".")
    if name == "robot_time":
        return 0.0, MAX_ROBOT_TIME, 0.0
    if name.endswith("_age"):
        return 0.0, MAX_AGE, MAX_AGE
    if name in ("ball.pink_pixels", "ball.pink_pixels_208"):
        return 0.0, float(REFERENCE_PIXELS), 0.0
    if name in ("ball.x", "ball.y") or key == "direction" or name == "clap_direction":
        return -1.0, 1.0, 0.0
    if key.endswith("_db"):
        return floor, 10.0, floor  # full scale reads 0 dB at most; 10 dB of headroom
    if part == "distances":
        far = ers7.device(key).range[1]
        return 0.0, far, far
    if part == "accel":
        lo, hi = ers7.device(key).range
        return lo, hi, 0.0
    if part == "joints":
        return -math.pi, math.pi, 0.0
    return 0.0, 1.0, 0.0  # flags and fractions


_RULES = np.array([_rule(name) for name in Observation.FIELDS], dtype=np.float32)
OBSERVATION_LOW: np.ndarray = _RULES[:, 0].copy()
OBSERVATION_HIGH: np.ndarray = _RULES[:, 1].copy()
_MISSING = _RULES[:, 2].copy()


def encode_observation(obs: Observation) -> np.ndarray:
    """The env's observation: ``obs.to_vector()`` with NaNs replaced and values clipped (see the
    module docstring), float32 in :attr:`Observation.FIELDS` order."""
    vec = obs.to_vector(np.float32)
    vec = np.where(np.isnan(vec), _MISSING, vec)
    return np.clip(vec, OBSERVATION_LOW, OBSERVATION_HIGH).astype(np.float32)


def back_pat_reward(observation: Observation, action: np.ndarray, info: dict[str, Any]) -> float:
    """1 while the experimenter pats the robot's back (the paper's extrinsic reward), else 0."""
    return 1.0 if observation.back_pat else 0.0


def _span(value: float, limits: tuple[float, float]) -> float:
    lo, hi = limits
    return lo + (value + 1.0) * 0.5 * (hi - lo)


class AiboEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """A robot as a Gymnasium env (see the module docstring).

    Raises :class:`~aibo_driver.errors.InvalidCommand` if ``control_period`` is not whole
    milliseconds between 0.032 and 10 s, ``tilt_joint`` or ``render_mode`` is not one of its
    choices, or ``max_forward`` or ``max_turn`` is not positive; connecting to a URL raises what
    :func:`~aibo_driver.connect` raises.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 1 / 0.096}

    def __init__(
        self,
        robot: str | RobotAPI = DEFAULT_URL,
        control_period: float = 0.096,
        *,
        reward_fn: RewardFn | None = None,
        tilt_joint: Literal["neck", "headTilt"] = "neck",
        max_forward: float = ers7.WALK.max_forward,
        max_turn: float = ers7.WALK.max_turn,
        render_mode: str | None = None,
    ) -> None:
        ms = round(control_period * 1000) if isinstance(control_period, int | float) else 0
        if not 32 <= ms <= 10_000 or abs(ms / 1000 - control_period) > 1e-9:
            raise InvalidCommand(
                f"control_period must be whole ms between 0.032 and 10 s: {control_period!r}"
            )
        if tilt_joint not in ("neck", "headTilt"):
            raise InvalidCommand(f"tilt_joint must be neck or headTilt: {tilt_joint!r}")
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise InvalidCommand(f"render_mode must be None or rgb_array: {render_mode!r}")
        if not (max_forward > 0 and max_turn > 0):
            raise InvalidCommand("max_forward and max_turn must be > 0")
        self.control_period = ms / 1000
        self.reward_fn = reward_fn
        self.render_mode = render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / self.control_period}
        self._tilt = "neck" if tilt_joint == "neck" else "tilt"  # Robot.head()'s keyword
        self._pan_limits = ers7.joint("headPan").limit
        self._tilt_limits = ers7.joint(tilt_joint).limit
        self._max_forward, self._max_turn = float(max_forward), float(max_turn)
        self.observation_space = spaces.Box(OBSERVATION_LOW, OBSERVATION_HIGH, dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, (len(ACTION_FIELDS),), dtype=np.float32)
        # gymnasium.make() replaces this with the registered spec; a directly built env still
        # tells gymnasium's checker that it cannot be deterministic.
        self.spec = EnvSpec(
            ENV_ID,
            entry_point=f"{__name__}:AiboEnv",
            nondeterministic=True,
            kwargs={
                "robot": robot,
                "control_period": self.control_period,
                "reward_fn": reward_fn,
                "tilt_joint": tilt_joint,
                "max_forward": max_forward,
                "max_turn": max_turn,
            },
        )
        self._owns_robot = isinstance(robot, str)
        if isinstance(robot, str):
            from aibo_driver.robot import connect

            self.robot: RobotAPI = connect(robot)
        else:
            self.robot = robot
        self._closed = False
        self._boundary = self.robot.time()
        self._steps = 0
        self._camera_seq: int | None = None  # the robot frame number the policy saw last
        # Frame numbers count 32 ms work cycles; a camera loop at ``fps`` takes one frame every
        # this many of them (a robot URL without ``fps``: every cycle).
        fps = getattr(getattr(self.robot, "url", None), "fps", None)
        self._cycles_per_frame = 1.0 if not fps else max(1.0, 1.0 / (fps * ers7.TIMING.cycle))
        self._audio_gaps = 0

    # ------------------------------------------------------------------------ gymnasium API

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Stop walking, power the joints, look straight ahead and wait one control period.
        The world itself goes on (a robot cannot be rewound)."""
        super().reset(seed=seed)
        robot = self.robot
        robot.stop()
        robot.motors_on()
        robot.head(pan=0.0, **{self._tilt: 0.0}, duration=self.control_period)
        self._steps = 0
        frame = robot.camera()
        self._camera_seq = None if frame is None else frame.seq
        self._audio_gaps = robot.stats.audio_gaps
        self._boundary = robot.time()
        overrun = self._wait_period()
        _, vector, info = self._observe(overrun, 0.0, 0.0)
        return vector, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Send the walk and head commands, let one control period pass, observe.

        Raises :class:`~aibo_driver.errors.InvalidCommand` if ``action`` is not four finite
        numbers.
        """
        a = np.asarray(action, dtype=np.float64).reshape(-1)
        if a.shape != (len(ACTION_FIELDS),) or not np.all(np.isfinite(a)):
            raise InvalidCommand(f"action must be {len(ACTION_FIELDS)} finite numbers: {action!r}")
        robot = self.robot
        forward, turn = robot.walk(a[0] * self._max_forward, a[1] * self._max_turn)
        tilt = {self._tilt: _span(a[3], self._tilt_limits)}
        robot.head(pan=_span(a[2], self._pan_limits), **tilt, duration=self.control_period)
        overrun = self._wait_period()
        self._steps += 1
        observation, vector, info = self._observe(overrun, forward, turn)
        reward = 0.0 if self.reward_fn is None else float(self.reward_fn(observation, a, info))
        return vector, reward, False, False, info

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the latest camera frame as (H, W, 3) uint8 RGB (black before one)."""
        if self.render_mode != "rgb_array":
            return None
        with contextlib.suppress(CorruptFrame):  # frames=fetch: fetching it may fail too
            frame = self.robot.camera()
            if frame is not None:
                return np.ascontiguousarray(frame.bgr()[:, :, ::-1])
        return np.zeros((ers7.CAMERA.height, ers7.CAMERA.width, 3), np.uint8)

    def close(self) -> None:
        """Close the robot if the env opened it; otherwise just stop walking (idempotent)."""
        if self._closed:
            return
        self._closed = True
        if self._owns_robot:
            self.robot.close()
        else:
            with contextlib.suppress(AiboError):
                self.robot.stop()

    # ------------------------------------------------------------------------ internals

    def _wait_period(self) -> float:
        """Let one control period of robot time pass; returns how late (s) the boundary was."""
        period = self.control_period
        robot = self.robot
        if robot.lockstep:
            robot.advance(period)
            return 0.0
        self._boundary += period
        now = robot.time()
        late = max(0.0, now - self._boundary)
        if late > 0:  # the policy took too long: skip to the first boundary still ahead
            self._boundary += (math.floor(late / period) + 1) * period
        time.sleep(max(0.0, self._boundary - now) / robot.clock.rate)
        return late

    def _observe(
        self, overrun: float, forward: float, turn: float
    ) -> tuple[Observation, np.ndarray, dict[str, Any]]:
        robot = self.robot
        observation = robot.observe()
        now = robot.time()
        frame = robot.camera()
        stats = robot.stats
        rtt = robot.clock.rtt
        sensors_age = now - observation.robot_time + observation.sensors_age
        info = {
            "robot_time": now,
            "latency_ms": (now - observation.robot_time) * 1000.0,
            "frame_age_ms": math.nan if frame is None else (now - frame.robot_time) * 1000.0,
            "sensors_age_ms": sensors_age * 1000.0,
            "overrun_ms": overrun * 1000.0,
            "rtt_ms": math.nan if rtt is None else rtt * 1000.0,
            "dropped_frames": self._dropped(frame),
            "audio_gaps": stats.audio_gaps - self._audio_gaps,
            "forward": float(forward),
            "turn": float(turn),
            "steps": self._steps,
        }
        if frame is not None:
            self._camera_seq = frame.seq
        self._audio_gaps = stats.audio_gaps
        return observation, encode_observation(observation), info

    def _dropped(self, frame: CameraFrame | None) -> int:
        """Camera frames the robot took since the last one the policy saw, minus this one (by
        the robot's frame numbers, so a link that skips to the newest frame counts the same)."""
        if frame is None or self._camera_seq is None:
            return 0
        return max(0, round((frame.seq - self._camera_seq) / self._cycles_per_frame) - 1)


def register() -> None:
    """Register :data:`ENV_ID` with Gymnasium (idempotent; importing this module does it):
    ``gymnasium.make(ENV_ID)`` then gives an env on ``emulator://?lockstep=1``; pass
    ``robot=URL`` for another robot and ``max_episode_steps=N`` for episodes."""
    if ENV_ID not in gymnasium.registry:
        gymnasium.register(
            id=ENV_ID,
            entry_point=f"{__name__}:AiboEnv",
            nondeterministic=True,
            kwargs={"robot": DEFAULT_URL},
        )


register()  # importing the module registers too: gymnasium.make("aibo_driver.gym.env:" + ENV_ID)

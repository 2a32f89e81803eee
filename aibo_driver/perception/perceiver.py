"""Perception: ERS-7 camera frames, microphone chunks and sensor frames in, one observation out.

Pure (no sockets, threads or clocks): the driver's Robot feeds the latest streams in with
``defer_camera`` (or ``update_camera``)/``update_audio``/``update_sensors``; anyone reads
``Perception.observation()``. A deferred camera frame is decoded when an observation's ``ball`` or
``camera_age`` is first read, with the values an eager one would hold.
The features are the paper's (Soni & Singh, section III a): how much pink the camera sees and where,
whether the ball sits between the fore limbs, the intensity of the speaker's pure tone and of the
experimenter's whistle and claps at each ear, touch, IR distances, accelerometer and joints.
``OBSERVATION.md`` documents every field of :class:`Observation` and of its vector; a change of
layout or meaning bumps :attr:`Observation.VERSION`. The signal processing is in
:mod:`~aibo_driver.perception.vision` (frame decode, pink segmentation) and
:mod:`~aibo_driver.perception.hearing` (power spectrum, bands, ILD); their public names are
importable from here too.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

import numpy as np

from aibo_driver.errors import BadArgument, UnknownName
from aibo_driver.perception.hearing import band_mask, band_power, ild, power_spectrum
from aibo_driver.perception.touch import TOUCH_PADS, pad_pressed
from aibo_driver.perception.vision import (
    NO_BLOB,
    REFERENCE_PIXELS,
    PerceptionError,
    PinkBlob,
    frame_image,
    segment_pink,
    with_bytes,
)
from protocols import ers7

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping, Sequence

    from aibo_driver.types import AudioChunk, CameraFrame, HeldFrame, SensorFrame

__all__ = [
    "REFERENCE_PIXELS",
    "BallObservation",
    "Observation",
    "Perception",
    "PerceptionConfig",
    "PerceptionError",
    "PinkBlob",
    "SoundLevel",
    "band_mask",
    "band_power",
    "power_spectrum",
    "segment_pink",
]


BACK_PADS: tuple[str, ...] = tuple(n for n in TOUCH_PADS if n.startswith("back"))
SWITCHES: tuple[str, ...] = tuple(b.name for b in ers7.BUTTONS if b.kind == "switch")
DISTANCES: tuple[str, ...] = tuple(s.name for s in ers7.SENSORS if s.unit == "cm")
ACCEL: tuple[str, ...] = tuple(s.name for s in ers7.SENSORS if s.unit == "m/s2")
JOINTS: tuple[str, ...] = ers7.URBI_JOINT_ORDER

_NAN = math.nan
_DEFER_MAX = 32  # deferred camera frames kept at most (~100 kB of JPEG) before one is decoded


@dataclass(frozen=True, slots=True)
class PerceptionConfig:
    """Every threshold of the perception module. Angles in radians, frequencies in Hz, times in s.

    Pink is a box in YCrCb (OpenCV's channel order: Y, Cr, Cb), bounds inclusive. It starts from
    the URBI memory stick's own pink-ball colour map for the ERS-7 (``std.u``: Cb 120..190,
    Cr 150..230), with Cr's floor lowered to 145 so that a dimly lit ball is still partly pink,
    Cb's floor raised to 124 to keep beige carpet and skin out (both have Cb < 118), and a floor on
    Y because the chroma of near-black pixels is JPEG noise. Chroma shrinks with brightness, so in
    dim light fewer of the ball's pixels fall in the box: that is deliberate (the paper's Fig. 8
    hill-climbs the nearness threshold *because* of it), so no step here normalises brightness.
    OBSERVATION.md gives the calibration.

    Raises :class:`~protocols.errors.BadArgument` (a ``ValueError``) for pink bounds that are not
    3 values 0..255 with lower <= upper, an empty or negative band, or a negative time constant,
    hold time or pixel threshold.
    """

    pink_lower: tuple[int, int, int] = (24, 145, 124)
    pink_upper: tuple[int, int, int] = (255, 230, 190)
    #: Smallest connected pink blob (in 208x160 pixels) that counts as the ball.
    min_ball_pixels: float = 20.0
    #: Check Ball: the camera looks down at the fore limbs when neck + headTilt is at most this
    #: (negative is down; the Check Ball pose is about neck -1.0, headTilt -0.1) and |headPan| is at
    #: most ``head_down_pan``...
    head_down_pitch: float = -1.0
    head_down_pan: float = 0.35
    #: ...and the ball is between them when the pink blob covers at least this many 208x160 pixels
    #: (half the frame: a ball held against the chest fills it) with its centroid at or below
    #: ``forelimb_min_y`` (image y, -1 top .. +1 bottom; a ball further ahead sits high).
    forelimb_min_pixels: float = 0.5 * REFERENCE_PIXELS
    forelimb_min_y: float = -0.35
    #: The play room speaker's pure tone and the half width of its band.
    tone_hz: float = 2000.0
    tone_halfwidth_hz: float = 100.0
    #: The experimenter's whistle band.
    whistle_band_hz: tuple[float, float] = (2700.0, 3700.0)
    #: The broadband (clap) band; the tone and whistle bands are taken out of it.
    broadband_hz: tuple[float, float] = (200.0, 7800.0)
    #: Exponential smoothing of the reported levels; 0 reports each chunk as it is.
    level_time_constant: float = 0.1
    #: Levels below this (dB re full scale) are reported as this.
    level_floor_db: float = -100.0
    #: A clap: the broadband level of one chunk rises this much over its running background...
    clap_rise_db: float = 12.0
    #: ...and reaches at least this level.
    clap_min_db: float = -50.0
    clap_background_time_constant: float = 1.0
    #: Clap and back-pat flags stay set this long (robot time) so a slow reader does not miss them.
    event_hold: float = 0.3

    def __post_init__(self) -> None:
        try:
            self._check()
        except (TypeError, ValueError) as err:
            if isinstance(err, BadArgument):
                raise
            raise BadArgument(
                f"PerceptionConfig has a value of the wrong type or shape: {err}"
            ) from None

    def _check(self) -> None:
        lo, hi = self.pink_lower, self.pink_upper
        if (
            len(lo) != 3
            or len(hi) != 3
            or any(not 0 <= a <= b <= 255 for a, b in zip(lo, hi, strict=True))
        ):
            raise BadArgument(f"pink bounds must be 3 ints 0..255 with lower <= upper: {lo}, {hi}")
        bands = {
            "tone": (self.tone_hz - self.tone_halfwidth_hz, self.tone_hz + self.tone_halfwidth_hz),
            "whistle": self.whistle_band_hz,
            "broadband": self.broadband_hz,
        }
        for name, (f0, f1) in bands.items():
            if not 0.0 <= f0 < f1:
                raise BadArgument(f"{name} band must satisfy 0 <= low < high Hz, got {f0}..{f1}")
        times = (self.level_time_constant, self.clap_background_time_constant, self.event_hold)
        if min(times) < 0 or self.min_ball_pixels < 0 or self.forelimb_min_pixels < 0:
            raise BadArgument("time constants, hold times and pixel thresholds must be >= 0")


# ---------------------------------------------------------------------------- observation


@dataclass(frozen=True, slots=True)
class BallObservation:
    """What the camera says about the pink ball (see OBSERVATION.md, ``ball.*``)."""

    pink_pixels: int = 0  # pink pixels at the frame's own resolution
    pink_pixels_208: float = 0.0  # the same scaled to 208x160
    pink_fraction: float = 0.0  # pink pixels / frame pixels
    visible: bool = False  # the largest pink blob has >= min_ball_pixels (208x160)
    x: float = _NAN  # largest blob's centroid, -1 left .. +1 right; NaN when not visible
    y: float = _NAN  # -1 top .. +1 bottom; NaN when not visible
    head_down: bool = False  # the head pose looks at the fore limbs (Check Ball)
    between_forelimbs: bool = False  # head_down and a big pink blob low in the frame


@dataclass(frozen=True, slots=True)
class SoundLevel:
    """Level of one band at each ear, in dB re full scale (an int16 full-scale sine is -3 dB)."""

    left_db: float = _NAN
    right_db: float = _NAN
    #: Inter-aural level difference (L - R) / (L + R) of RMS amplitudes: +1 all left, -1 all right.
    direction: float = 0.0


def _field_names() -> tuple[str, ...]:
    ball = tuple(f"ball.{f}" for f in BallObservation.__dataclass_fields__)
    sound = [
        f"{s}.{f}"
        for s in ("tone", "whistle", "broadband")
        for f in SoundLevel.__dataclass_fields__
    ]
    return (
        "robot_time",
        "camera_age",
        "audio_age",
        "sensors_age",
        *ball,
        *sound,
        "clap",
        "clap_direction",
        *(f"touch.{n}" for n in TOUCH_PADS),
        "back_pat",
        *(f"buttons.{n}" for n in SWITCHES),
        *(f"distances.{n}" for n in DISTANCES),
        *(f"accel.{n}" for n in ACCEL),
        *(f"joints.{n}" for n in JOINTS),
    )


_FIELDS = _field_names()
_FIELD_SET = frozenset(_FIELDS)
_DICT_PARTS = {"touch": bool, "buttons": bool, "distances": float, "accel": float, "joints": float}
_PARTS = {
    "ball": BallObservation,
    "tone": SoundLevel,
    "whistle": SoundLevel,
    "broadband": SoundLevel,
}


@dataclass(frozen=True, slots=True)
class Observation:
    """One observation vector, SI units and robot time. Field by field in OBSERVATION.md.

    Missing data reads NaN (never-seen stream ages, sensors not yet reported, ball position when not
    visible); flags read False.
    """

    VERSION: ClassVar[int] = 1
    #: Vector layout: dotted names, ``part.key`` for nested values (``joints.headPan``).
    FIELDS: ClassVar[tuple[str, ...]] = _FIELDS

    robot_time: float  # s: newest robot time seen on any stream
    camera_age: float  # s: robot_time minus the newest camera frame's time
    audio_age: float
    sensors_age: float
    ball: BallObservation
    tone: SoundLevel
    whistle: SoundLevel
    broadband: SoundLevel
    clap: bool  # a clap onset within event_hold of the newest audio
    clap_direction: float  # ILD at that onset (0 when no clap is held)
    touch: dict[str, bool]  # headSensor, backSensorF/M/R after Sony's hysteresis
    back_pat: bool  # a back pad is touched, or was within event_hold
    buttons: dict[str, bool]  # paws, chinSensor, WIFIswitch
    distances: dict[str, float]  # m: distanceNear, distance, distanceChest
    accel: dict[str, float]  # m/s^2: accelX, accelY, accelZ
    joints: dict[str, float]  # rad: the 18 joints in ers7.URBI_JOINT_ORDER

    def get(self, name: str) -> float | bool | int:
        """The value of one vector field by its dotted name (``"ball.x"``, ``"joints.neck"``).

        Raises :class:`~protocols.errors.UnknownName` (a ``KeyError``) if ``name`` is not one of
        :attr:`FIELDS`.
        """
        if not isinstance(name, str) or name not in _FIELD_SET:
            raise UnknownName(f"no observation field {name!r}; the fields are Observation.FIELDS")
        part, _, key = name.partition(".")
        value = getattr(self, part)
        if not key:
            return value
        return value[key] if part in _DICT_PARTS else getattr(value, key)

    def to_vector(self, dtype: type = np.float32) -> np.ndarray:
        """The observation as a flat array in :attr:`FIELDS` order (flags 0/1, missing NaN).

        float32 keeps robot_time to ~2 ms for the first 4.6 hours; pass ``np.float64`` for more.
        """
        return np.array([self.get(name) for name in _FIELDS], dtype=dtype)

    @classmethod
    def from_vector(cls, vector: Sequence[float] | np.ndarray) -> Observation:
        """Rebuild an observation from :meth:`to_vector` output (for the Link, logs and replays).

        Raises :class:`~protocols.errors.BadArgument` (a ``ValueError``) if it does not hold
        exactly the :attr:`FIELDS` of this :attr:`VERSION`.
        """
        try:
            v = np.asarray(vector, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise BadArgument(f"observation vector must be numbers: {err}") from None
        if v.shape != (len(_FIELDS),):
            raise BadArgument(
                f"observation vector v{cls.VERSION} has {len(_FIELDS)} values, got {v.shape}"
            )
        parts: dict[str, dict[str, float]] = {}
        top: dict[str, float] = {}
        for name, value in zip(_FIELDS, v.tolist(), strict=True):
            part, _, key = name.partition(".")
            if key:
                parts.setdefault(part, {})[key] = value
            else:
                top[name] = value
        kwargs: dict[str, object] = {
            "robot_time": top["robot_time"],
            "camera_age": top["camera_age"],
            "audio_age": top["audio_age"],
            "sensors_age": top["sensors_age"],
            "clap": bool(top["clap"]),
            "clap_direction": top["clap_direction"],
            "back_pat": bool(top["back_pat"]),
        }
        for part, kind in _DICT_PARTS.items():
            kwargs[part] = {k: kind(x) for k, x in parts[part].items()}
        for part, klass in _PARTS.items():
            kwargs[part] = _rebuild(klass, parts[part])
        return cls(**kwargs)  # type: ignore[arg-type]


def _rebuild(klass: type, values: Mapping[str, float]) -> object:
    defaults = klass()
    out = {}
    for key, value in values.items():
        kind = type(getattr(defaults, key))
        out[key] = kind(value) if kind is not float else value
    return klass(**out)


class _DeferredCamera:
    """The camera fields of one observation (``ball``, ``camera_age``) before anybody read them:
    the frame is decoded and segmented on the first read (see :meth:`Perception.defer_camera`),
    and the values are exactly those an eager observation would have held."""

    __slots__ = ("_head_down", "_now", "_source", "_values")

    def __init__(self, perception: Perception, view: _CameraView, now: float,
                 head_down: bool) -> None:
        self._source: tuple[Perception, _CameraView] | None = (perception, view)
        self._now = now
        self._head_down = head_down
        self._values: dict[str, object] | None = None

    def value(self, name: str) -> object:
        values = self._values
        if values is None:
            source = self._source  # None: another thread has just set _values
            if source is None:
                values = self._values
                assert values is not None
                return values[name]
            perception, view = source  # threads both here compute the same values
            blob, camera_time = perception._resolve(view)
            values = {
                "ball": _ball(blob, self._head_down, perception.config),
                "camera_age": self._now - camera_time,
            }
            self._values = values
            self._source = None  # the frames can go
        return values[name]


def _deferrable(name: str) -> property:
    """Observation's ``name`` field read through its slot, resolving a _DeferredCamera there
    the first time (the slot then holds the value: later reads, ==, repr, pickling, replace and
    to_vector see a plain field)."""
    slot = Observation.__dict__[name]  # the dataclass's slot descriptor

    def get(self: Observation) -> object:
        value = slot.__get__(self, Observation)
        if type(value) is _DeferredCamera:
            value = value.value(name)
            slot.__set__(self, value)
        return value

    return property(get, slot.__set__, doc=f"The observation's {name} (see OBSERVATION.md).")


for _name in ("ball", "camera_age"):
    setattr(Observation, _name, _deferrable(_name))


def _ball(blob: PinkBlob, head_down: bool, c: PerceptionConfig) -> BallObservation:
    """The ball fields of a segmentation, with the head pose's ``head_down``."""
    blob_208 = blob.scaled(blob.blob_pixels)
    visible = blob_208 >= max(c.min_ball_pixels, 1e-9)
    between = (
        head_down
        and visible
        and blob_208 >= c.forelimb_min_pixels
        and blob.y >= c.forelimb_min_y
    )
    return BallObservation(
        pink_pixels=blob.pink_pixels,
        pink_pixels_208=blob.scaled(blob.pink_pixels),
        pink_fraction=blob.pink_pixels / blob.frame_pixels,
        visible=visible,
        x=blob.x if visible else _NAN,
        y=blob.y if visible else _NAN,
        head_down=head_down,
        between_forelimbs=between,
    )


class _CameraView:
    """The camera state (segmentation, robot time) once one more frame has been fed with
    :meth:`Perception.defer_camera`: the frame's if it decodes, else the previous state
    (``prev``: the view before, or a known (blob, time)). ``result`` caches it."""

    __slots__ = ("depth", "frame", "latest", "on_corrupt", "prev", "result")

    def __init__(
        self,
        frame: CameraFrame,
        prev: _CameraView | tuple[PinkBlob, float],
        on_corrupt: Callable[[PerceptionError], None] | None,
    ) -> None:
        self.frame: CameraFrame | None = frame
        self.prev = prev
        self.on_corrupt = on_corrupt
        self.result: tuple[PinkBlob, float] | None = None
        earlier, self.depth = (
            (prev.latest, prev.depth + 1) if isinstance(prev, _CameraView) else (prev[1], 1)
        )
        t = float(frame.robot_time)
        # The newest camera time this state can have, whichever frames decode (NaN: none).
        self.latest = earlier if math.isnan(t) or earlier > t else t


# ---------------------------------------------------------------------------- perception


def _raw_bound(bound: np.ndarray) -> np.ndarray:
    """A YCrCb bound of the pink box (full-range JPEG levels) for raw frames: URBI's studio range
    (:data:`protocols.ers7.URBI_YCBCR`) in Y, Cb, Cr order; 0 and 255 stay open ends (a robot's
    raw frame may go past the nominal 16..235)."""
    studio = np.array(ers7.URBI_YCBCR.from_full(*bound.tolist()), np.uint8)
    studio[(bound == 0) | (bound == 255)] = bound[(bound == 0) | (bound == 255)]
    return studio[[0, 2, 1]]


class Perception:
    """Turns the robot's streams into :class:`Observation` s. Not thread-safe: one feeder."""

    def __init__(self, config: PerceptionConfig | None = None) -> None:
        self.config = config if config is not None else PerceptionConfig()
        c = self.config
        self._floor_power = 10.0 ** (c.level_floor_db / 10.0)
        tone = (c.tone_hz - c.tone_halfwidth_hz, c.tone_hz + c.tone_halfwidth_hz)
        self._bands = (tone, c.whistle_band_hz, c.broadband_hz)
        self._band_cache: dict[tuple[int, float], tuple[np.ndarray, tuple[slice, ...]]] = {}
        # latest times per stream
        self._camera_time = _NAN
        self._audio_time = _NAN
        self._sensors_time = _NAN
        # camera: the pink box for YCrCb (decoded JPEG) and for YCbCr (raw) frames
        lower, upper = np.array(c.pink_lower, np.uint8), np.array(c.pink_upper, np.uint8)
        self._pink = {False: (lower, upper), True: (_raw_bound(lower), _raw_bound(upper))}
        self._camera_buffers: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = {}
        self._blob = NO_BLOB
        # defer_camera: the state after the frames fed since (None: _blob/_camera_time is it)
        self._camera_view: _CameraView | None = None
        self._camera_lock = threading.Lock()  # a deferred frame may be decoded in any thread
        # audio: smoothed mean-square levels (tone, whistle, broadband) x (L, R)
        self._levels: np.ndarray | None = None
        self._last_samples: np.ndarray | None = None
        self._clap_background: float | None = None
        self._clap_time = -math.inf
        self._clap_direction = 0.0
        # sensors
        self._touch = dict.fromkeys(TOUCH_PADS, False)
        self._back_touch_time = -math.inf
        self._buttons = dict.fromkeys(SWITCHES, False)
        self._distances = dict.fromkeys(DISTANCES, _NAN)
        self._accel = dict.fromkeys(ACCEL, _NAN)
        self._joints = dict.fromkeys(JOINTS, _NAN)

    # -- camera
    def update_camera(self, frame: CameraFrame) -> None:
        """Segment the pink ball in a JPEG or raw YCbCr frame (208x160, 104x80 or 52x40).

        Raises :class:`PerceptionError` for a frame that does not decode (the state is kept).
        """
        if self._camera_view is not None:  # deferred frames first: they came before this one
            self._blob, self._camera_time = self._resolve(self._camera_view)
            self._camera_view = None
        with self._camera_lock:  # the buffers are shared with deferred frames' decoding
            self._blob, self._camera_time = self._segment(frame)

    def defer_camera(
        self, frame: CameraFrame, on_corrupt: Callable[[PerceptionError], None] | None = None
    ) -> None:
        """:meth:`update_camera`, but the frame is decoded only when an observation's ``ball``
        or ``camera_age`` is read: a brain that looks at the ball now and then decodes a frame
        now and then. Every value read is the one :meth:`update_camera` would have given.

        A frame that does not decode is found when it is decoded (the previous good frame's
        state is kept, as with update_camera): ``on_corrupt(err)`` is called then, in the
        thread that read the observation. A frame superseded before anybody looked is never
        decoded, so it is never reported.
        """
        view = self._camera_view
        if view is not None and view.result is not None:  # decoded since: that is the state
            self._blob, self._camera_time = view.result
            view = None
        prev = view if view is not None else (self._blob, self._camera_time)
        self._camera_view = view = _CameraView(frame, prev, on_corrupt)
        if view.depth > _DEFER_MAX:  # bound the frames kept: decode the newest (it usually is)
            self._blob, self._camera_time = self._resolve(view)
            self._camera_view = None

    def _resolve(self, view: _CameraView) -> tuple[PinkBlob, float]:
        """The camera state of ``view``: its newest frame that decodes, newest first."""
        with self._camera_lock:
            chain: list[_CameraView] = []
            node: _CameraView | tuple[PinkBlob, float] = view
            while isinstance(node, _CameraView) and node.result is None:
                frame = node.frame
                assert frame is not None  # a view without a result still holds its frame
                try:
                    result = self._segment(frame)
                except PerceptionError as err:
                    if node.on_corrupt is not None:
                        node.on_corrupt(err)
                    chain.append(node)
                    node = node.prev
                    continue
                chain.append(node)
                break
            else:
                result = node.result if isinstance(node, _CameraView) else node
            for done in chain:  # every view from the good frame on has its state
                done.result, done.frame, done.prev, done.on_corrupt = result, None, result, None
            assert view.result is not None
            return view.result

    def _segment(self, frame: CameraFrame | HeldFrame) -> tuple[PinkBlob, float]:
        """(segmentation, robot time) of one frame; raises :class:`PerceptionError`."""
        frame = with_bytes(frame)
        size = (int(frame.height), int(frame.width))
        buffers = self._camera_buffers.get(size)
        if buffers is None:  # reused frame after frame: no fresh 100 kB arrays 30 times a second
            buffers = np.empty((*size, 3), np.uint8), np.empty(size, np.uint8)
            self._camera_buffers = {size: buffers}
        image, is_ycbcr = frame_image(frame, out=buffers[0])
        lower, upper = self._pink[is_ycbcr]
        return segment_pink(image, lower, upper, mask=buffers[1]), float(frame.robot_time)

    # -- audio
    def update_audio(self, chunk: AudioChunk) -> None:
        """Measure the tone, whistle and broadband levels of one stereo chunk and detect claps."""
        samples = np.asarray(chunk.samples)
        if samples.dtype != np.int16 or samples.ndim != 2 or samples.shape[1] != 2:
            raise PerceptionError(
                f"audio chunk must be (N, 2) int16, got {samples.shape} {samples.dtype}"
            )
        rate = float(chunk.rate)
        if samples.shape[0] < 64 or not rate > 0:
            raise PerceptionError(f"audio chunk too short or bad rate: {samples.shape[0]} @ {rate}")
        c = self.config
        # A Hann window all but ignores the ends of a chunk, where a clap may start or end. So the
        # window straddling the boundary with the previous chunk is analysed too: Hann windows at
        # 50% overlap weigh every sample alike.
        last = self._last_samples
        if last is not None and chunk.gap == 0 and last.shape == samples.shape:
            half = samples.shape[0] // 2
            # Two windows from one copy: [last[half:], samples[:half]] and [samples].
            windows = np.concatenate((last[half:], samples[:half], samples)).reshape(2, -1, 2)
        else:
            windows = samples[None]
        self._last_samples = samples
        # Both windows in one FFT; the band sums add the bins in the same order as one by one.
        freqs, power = power_spectrum(windows, rate)
        bins, bands = self._bands_of(freqs, rate)
        picked = power.take(bins, axis=1)  # the bands' bins side by side, each band a slice
        raws = np.empty((len(windows), len(bands), 2), power.dtype)
        for j, where in enumerate(bands):  # as power[:, mask].sum(axis=1), without the masking
            np.add.reduce(picked[:, where], axis=1, out=raws[:, j])
        # (tone, whistle, broadband) x (L, R) over the chunk: the windows' mean
        raw = raws[0] if len(raws) == 1 else (raws[0] + raws[1]) / 2
        dt = samples.shape[0] / rate
        if self._levels is None or c.level_time_constant == 0:
            self._levels = raw
        else:
            self._levels = self._levels + (1.0 - math.exp(-dt / c.level_time_constant)) * (
                raw - self._levels
            )
        # The window with the loudest broadband (its mean over both ears, ties: the first).
        loudness = ((raws[:, 2, 0] + raws[:, 2, 1]) / 2).tolist()
        loudest = max(range(len(loudness)), key=loudness.__getitem__)
        left, right = raws[loudest, 2]  # float32, as _ild always compared them
        self._detect_clap(loudness[loudest], left, right, dt, float(chunk.robot_time))
        self._audio_time = float(chunk.robot_time)

    def _bands_of(self, freqs: np.ndarray, rate: float) -> tuple[np.ndarray, tuple[slice, ...]]:
        """The bins of the tone, whistle and broadband bands one after the other, and each
        band's slice of them; claps are broadband, so the broadband band leaves out the narrow
        tone and whistle bands."""
        key = (len(freqs), rate)
        if key not in self._band_cache:
            tone, whistle, broad = self._bands
            masks = (
                band_mask(freqs, tone),
                band_mask(freqs, whistle),
                band_mask(freqs, broad, exclude=(tone, whistle)),
            )
            bins = [np.flatnonzero(m) for m in masks]
            ends = np.cumsum([len(b) for b in bins]).tolist()
            slices = tuple(slice(e - len(b), e) for b, e in zip(bins, ends, strict=True))
            self._band_cache[key] = (np.concatenate(bins), slices)
        return self._band_cache[key]

    def _detect_clap(self, power: float, left, right, dt: float, t: float) -> None:
        """``power``: a window's broadband mean square over both ears; ``left``, ``right``: at
        each ear."""
        c = self.config
        if self._clap_background is None:
            self._clap_background = max(power, self._floor_power)
        background = self._clap_background
        rise_db = 10.0 * math.log10(max(power, self._floor_power) / background)
        loud_db = 10.0 * math.log10(max(power, self._floor_power))
        if rise_db >= c.clap_rise_db and loud_db >= c.clap_min_db:
            self._clap_time = t
            self._clap_direction = ild(left, right, self._floor_power)
        else:  # only quiet chunks teach the background, so a clap does not raise its own bar
            tau = c.clap_background_time_constant
            alpha = 1.0 if tau == 0 else 1.0 - math.exp(-dt / tau)
            background += alpha * (power - background)
            self._clap_background = max(background, self._floor_power)

    # -- sensors
    def update_sensors(self, frame: SensorFrame) -> None:
        """Take joints, touch (with Sony's on/off hysteresis), switches, IR and accelerometer.

        Devices missing from a frame keep their last value (the head IRs take turns on the ERS-7).
        """
        accel = tuple(frame.accel)
        if len(accel) != 3:  # checked first: a bad frame changes nothing
            raise PerceptionError(f"accel must be (x, y, z), got {accel!r}")
        t = float(frame.robot_time)
        for name, value in frame.touch.items():
            if name in self._touch and math.isfinite(value):
                self._touch[name] = pad_pressed(name, value, self._touch[name])
        if any(self._touch[n] for n in BACK_PADS):
            self._back_touch_time = t
        _merge(self._buttons, frame.buttons, bool)  # type: ignore[arg-type]
        _merge(self._distances, frame.distances)
        _merge(self._joints, frame.joints)
        self._accel.update(zip(ACCEL, map(float, accel), strict=True))
        self._sensors_time = t

    # -- output
    def observation(self) -> Observation:
        """The observation from the latest input of every stream."""
        c = self.config
        view = self._camera_view
        if view is not None:
            if view.result is not None:  # decoded already (an observation's ball was read)
                self._blob, self._camera_time = view.result
                self._camera_view = view = None
            else:
                others = [t for t in (self._audio_time, self._sensors_time) if not math.isnan(t)]
                # robot_time is the newest stream time: it needs the frames decoded unless no
                # camera time they may leave is newer than the other streams' (lockstep: same).
                if not others or view.latest > max(others):
                    self._blob, self._camera_time = self._resolve(view)
                    self._camera_view = view = None
        camera_time = _NAN if view is not None else self._camera_time
        streams = (camera_time, self._audio_time, self._sensors_time)
        times = [t for t in streams if not math.isnan(t)]
        now = max(times) if times else _NAN
        pitch = self._joints["neck"] + self._joints["headTilt"]
        pan = abs(self._joints["headPan"])
        head_down = bool(pitch <= c.head_down_pitch and pan <= c.head_down_pan)
        if view is None:
            ball: BallObservation | _DeferredCamera = _ball(self._blob, head_down, c)
            camera_age: float | _DeferredCamera = now - self._camera_time
        else:
            ball = camera_age = _DeferredCamera(self, view, now, head_down)
        tone, whistle, broad = self._sound_levels()
        clap = self._audio_time - self._clap_time <= c.event_hold
        back_pat = any(self._touch[n] for n in BACK_PADS) or (
            self._sensors_time - self._back_touch_time <= c.event_hold
        )
        return Observation(
            robot_time=now,
            camera_age=camera_age,  # type: ignore[arg-type]  # a float once read
            audio_age=now - self._audio_time,
            sensors_age=now - self._sensors_time,
            ball=ball,  # type: ignore[arg-type]  # a BallObservation once read
            tone=tone,
            whistle=whistle,
            broadband=broad,
            clap=bool(clap),
            clap_direction=self._clap_direction if clap else 0.0,
            touch=dict(self._touch),
            back_pat=bool(back_pat),
            buttons=dict(self._buttons),
            distances=dict(self._distances),
            accel=dict(self._accel),
            joints=dict(self._joints),
        )

    def _sound_levels(self) -> tuple[SoundLevel, SoundLevel, SoundLevel]:
        if self._levels is None:
            return SoundLevel(), SoundLevel(), SoundLevel()
        floor = self._floor_power
        out = [
            SoundLevel(
                left_db=10.0 * math.log10(floor if floor > left else left),  # max()
                right_db=10.0 * math.log10(floor if floor > right else right),
                direction=ild(left, right, floor),
            )
            for left, right in self._levels.tolist()  # Python floats
        ]
        return out[0], out[1], out[2]


def _merge(into: dict[str, float], values: Mapping[str, float], kind: type = float) -> None:
    """``into[name] = kind(value)`` for each name of ``values`` that ``into`` has, in order."""
    if into.keys() >= values.keys():  # the usual frame: in C (and in the same order)
        into.update(zip(values.keys(), map(kind, values.values()), strict=True))
        return
    for name, value in values.items():
        if name in into:
            into[name] = kind(value)

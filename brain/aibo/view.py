"""The brain's state on the live view (``aibo experiment --view``) and in the run's recording
(``--record``).

:func:`watcher` makes the ``attach`` hook of :func:`brain.aibo.experiments.run_experiment`:
given the run's robot it starts a :class:`~aibo_driver.view.publisher.StreamTap` (camera,
sensors, microphones, ``/perception``) to the sinks asked for, and returns a
:class:`BrainChannels` that turns each record the agent logs (its event log's lines) into
messages on ``/brain/*`` topics, robot-time stamped:

============================  ===========================================================
``/brain/state``              per decision: the abstract state (Fig. 4: ball, destination)
                              it led to, the skill, the learned option in charge, outcome
``/brain/decision``           per decision: the whole record (events, intrinsic reward...)
``/brain/salient``            a salient event and its intrinsic reward
``/brain/pat``                the experimenter's pat (the task's reward)
``/brain/thresholds``         the hill-climbed thresholds, per decision and per trial
``/brain/option_created``     a learned option is made
``/brain/run``                the run's start and end
============================  ===========================================================

The brain is never delayed: the view's ``publish`` does not block, a recorder writes as the
agent's event log does, and the tap reads the robot like any other consumer.
"""

from __future__ import annotations

import contextlib
import logging
import math
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any

from aibo_driver.api import RobotAPI
from aibo_driver.errors import AiboError
from aibo_driver.recording.messages import event_message, json_record

__all__ = ["TOPICS", "BrainChannels", "watcher"]

log = logging.getLogger(__name__)

#: The agent's record kind -> its topic.
TOPICS = {
    "decision": "/brain/decision",
    "salient": "/brain/salient",
    "pat": "/brain/pat",
    "tune": "/brain/thresholds",
    "option_created": "/brain/option_created",
    "start": "/brain/run",
    "end": "/brain/run",
}

Observer = Callable[[dict[str, Any]], None]

#: Microphone chunks (32 ms each) the tap may queue when a recording is among its sinks.
_RECORD_AUDIO_QUEUE = 1024


class BrainChannels:
    """The agent's records -> ``/brain/*`` messages handed to every sink's ``write_record``
    (a view's or a Recorder's). Robot time: the run's start plus the record's ``t``; a record
    without a finite ``t`` takes the previous one's, and times never go back on a topic. The
    agent's ``t`` counts from its first observation's robot time, which it does not emit: the
    start is taken as the latest sensor frame's time at the first record (an observation's
    time is its sensor frame's), exact unless a frame arrived between the agent's observation
    and its record (then one 32 ms cycle late); the robot's clock estimate, which runs ahead of
    the frames by their latency, is the fallback before any frame."""

    def __init__(self, robot: RobotAPI, sinks: Sequence[Any]) -> None:
        self._robot = robot
        self._sinks = list(sinks)
        self._t0: float | None = None
        self._last: dict[str, float] = {}
        self._seq: dict[str, int] = {}
        self.published = 0
        #: per sink (by position in ``sinks``), the records it refused (closed, disk full...)
        self.errors = [0] * len(self._sinks)

    def __call__(self, record: dict[str, Any]) -> None:
        kind = record.get("kind")
        topic = TOPICS.get(str(kind))
        if topic is None:  # the header: not a brain event
            return
        t = record.get("t")
        if self._t0 is None:
            self._t0 = self._frame_time() - (t if isinstance(t, int | float) else 0.0)
        data = {k: v for k, v in record.items() if k != "t"}
        when = self._t0 + t if isinstance(t, int | float) and math.isfinite(t) else None
        if kind == "decision":
            state = list(record.get("next_state") or [None, None])
            self._send("/brain/state", when, {
                "ball": state[0], "destination": state[1], "skill": record.get("skill"),
                "option": record.get("option"), "outcome": record.get("outcome"),
                "intrinsic_reward": record.get("intrinsic_reward"),
                "events": record.get("events", []),
            })
            self._send("/brain/thresholds", when, dict(record.get("thresholds") or {}))
            self._send(topic, when, data)
        else:
            self._send(topic, when, data)

    def _frame_time(self) -> float:
        try:
            return float(self._robot.sensors(timeout=0).robot_time)
        except AiboError:  # no frame yet (Timeout): the clock's estimate
            return float(self._robot.time())

    def _send(self, topic: str, when: float | None, data: dict[str, Any]) -> None:
        last = self._last.get(topic, 0.0)
        robot_time = max(last, when if when is not None else max(self._last.values(), default=0))
        self._last[topic] = robot_time
        seq = self._seq.get(topic, 0)
        self._seq[topic] = seq + 1
        record = json_record(topic, "aibo.Event", event_message(robot_time, data), seq)
        for i, sink in enumerate(self._sinks):
            try:
                sink.write_record(record)
            except (AiboError, OSError) as err:  # a closed recorder, a full disk: the run goes on
                self.errors[i] += 1
                if self.errors[i] == 1:
                    log.warning("brain channels: %s refused %s (%s); counting further refusals",
                                type(sink).__name__, topic, err)
        self.published += 1


def watcher(
    view: Any | None = None, record: Path | None = None, url: str = ""
) -> Callable[[RobotAPI], contextlib.AbstractContextManager[Observer]]:
    """The ``attach`` hook for :func:`~brain.aibo.experiments.run_experiment`: on the run's
    robot, publish its streams and the brain's channels on ``view`` (a
    :class:`~aibo_driver.view.server.ViewServer`) and/or record them to the MCAP file
    ``record``. Raises what :class:`~aibo_driver.recording.writer.Recorder` raises when the
    run starts (``record`` cannot be written)."""

    @contextlib.contextmanager
    def attach(robot: RobotAPI) -> Iterator[Observer]:
        from aibo_driver.recording.writer import Recorder
        from aibo_driver.view.publisher import AUDIO_QUEUE, StreamTap, ViewSink

        with contextlib.ExitStack() as stack:
            sinks: list[Any] = []
            if view is not None:
                sinks.append(ViewSink(view))
            if record is not None:
                # No observations: the recorder must not call the brain's robot.observe(); the
                # tap derives /touch, /leds and /tf for every sink.
                rec = Recorder(robot, record, url=url, observations=False, derived=False)
                stack.callback(rec.close)
                sinks.append(rec)
            # A recording is fed by the tap: latest-wins camera and sensors (lossy if the tap
            # falls behind), and an audio queue of ~33 s of chunks instead of the view's ~2 s;
            # the tap logs at the end what it never saw (docs/VIEW.md).
            queue = _RECORD_AUDIO_QUEUE if record else AUDIO_QUEUE
            tap = StreamTap(robot, sinks, audio_queue=queue)
            stack.callback(tap.close)
            yield BrainChannels(robot, sinks)

    return attach


def layout() -> str:
    """The Foxglove layout shipped as ``docs/foxglove/aibo-layout.json`` (built with
    foxglove-sdk's layout model): the camera, pink pixels against the hill-climbed ball
    threshold, sound levels against the sound threshold, the intrinsic reward of each salient
    event, the abstract state as a table, the room in 3D from the emulator's ground truth
    (``/tf``), the touch sensors' presses and releases, and the log."""
    import foxglove.layouts as fl

    from aibo_driver.perception.touch import TOUCH_SENSORS
    from aibo_driver.recording.messages import TOUCH_TOPIC, WORLD_FRAME

    def plot(title: str, *series: tuple[str, str]) -> Any:
        return fl.PlotPanel(title=title, config=fl.PlotConfig(paths=[
            fl.PlotSeries(value=value, label=label, enabled=True, timestamp_method="receiveTime")
            for value, label in series]))

    camera = fl.ImagePanel(title="camera", config=fl.ImageConfig(
        image_mode=fl.ImageModeConfig(image_topic="/camera/compressed")))
    pink = plot("pink pixels and the ball threshold",
                ("/perception.ball_pink_pixels_208", "pink pixels (208x160)"),
                ("/brain/thresholds.ball_pixels", "ball threshold"))
    sound = plot("sound levels (dB) and the sound threshold",
                 ("/perception.tone_left_db", "tone left"),
                 ("/perception.tone_right_db", "tone right"),
                 ("/brain/thresholds.sound_db", "sound threshold"))
    reward = plot("intrinsic reward per salient event",
                  ("/brain/salient.intrinsic_reward", "intrinsic reward"))
    state = fl.TablePanel(title="abstract state", config=fl.TableConfig(topic_path="/brain/state"))
    logs = fl.LogPanel(title="log", config=fl.LogConfig(topic_to_render="/log"))
    # /tf: the emulator's ground truth (absent on a real robot: the panel stays empty)
    room = fl.ThreeDeePanel(title="the room (emulator ground truth, /tf)", config=fl.ThreeDeeConfig(
        fixed_frame=WORLD_FRAME, follow_tf=WORLD_FRAME, follow_mode="follow-none"))
    touch = fl.StateTransitionsPanel(title="touch", config=fl.StateTransitionsConfig(paths=[
        fl.StateTransitionsSeries(value=f'{TOUCH_TOPIC}{{sensor=="{name}"}}.event', label=name,
                                  enabled=True, timestamp_method="receiveTime")
        for name in TOUCH_SENSORS]))

    def split(direction: str, *items: tuple[float, Any]) -> Any:
        return fl.SplitContainer(direction=direction, items=[
            fl.SplitItem(proportion=p, content=c) for p, c in items])

    return fl.Layout(content=split(
        "row",
        (1.0, split("column", (2.0, camera), (2.0, room), (1.0, state))),
        (1.2, split("column", (1.0, pink), (1.0, sound), (1.0, reward), (1.0, touch), (1.0, logs))),
    )).to_json()


if __name__ == "__main__":  # python -m brain.aibo.view > docs/foxglove/aibo-layout.json
    import json
    import sys

    sys.stdout.write(json.dumps(json.loads(layout()), indent=2) + "\n")

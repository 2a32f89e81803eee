"""The shipped Foxglove layout is the one brain.aibo.view.layout() builds (with foxglove-sdk's
layout model), and every topic its panels read is one the view or a recording publishes."""

import json
import re
from pathlib import Path

from aibo_driver.perception.touch import TOUCH_SENSORS
from aibo_driver.recording.messages import (
    DERIVED_TOPICS,
    PERCEPTION_FIELDS,
    PERCEPTION_TOPIC,
    RESERVED_TOPICS,
)
from brain.aibo.view import TOPICS, layout

SHIPPED = Path(__file__).resolve().parents[2] / "docs" / "foxglove" / "aibo-layout.json"


def test_the_shipped_layout_is_the_built_one():
    assert json.loads(SHIPPED.read_text()) == json.loads(layout())


def test_every_panel_reads_a_published_topic_and_field():
    text = SHIPPED.read_text()
    topics = set(re.findall(r'"(/[a-z_/]+)(?:\.|"|\{)', text))
    known = RESERVED_TOPICS | DERIVED_TOPICS | {PERCEPTION_TOPIC, "/brain/state", *TOPICS.values()}
    assert topics and topics <= known, topics - known
    fields = set(re.findall(r'"/perception\.([a-z0-9_]+)"', text))
    assert fields <= {f.replace(".", "_") for f in PERCEPTION_FIELDS}
    touched = re.findall(r'/touch\{sensor==\\"([A-Za-z]+)\\"\}\.event', text)
    assert set(touched) == set(TOUCH_SENSORS)

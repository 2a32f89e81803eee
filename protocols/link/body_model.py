"""A summary and digest of the ERS-7 body model (protocols/ers7.py) for the Link's hello.

Both ends of a Link read joint names, limits and stream layouts from their own copy of the body
model; the digest tells a client at once whether the server's copy is the same.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any

from protocols import ers7

__all__ = ["digest", "summary"]


def _tables() -> dict[str, Any]:
    def rows(items) -> list[dict[str, Any]]:
        return [dataclasses.asdict(item) for item in items]

    return {
        "joints": rows(ers7.JOINTS),
        "leds": rows(ers7.LEDS),
        "sensors": rows(ers7.SENSORS),
        "buttons": rows(ers7.BUTTONS),
        "camera": dataclasses.asdict(ers7.CAMERA),
        "audio": rows(ers7.AUDIO),
        "timing": dataclasses.asdict(ers7.TIMING),
    }


def digest() -> str:
    """``sha256:`` and the first 16 hex digits of the canonical JSON of every body-model table."""
    text = json.dumps(_tables(), sort_keys=True, separators=(",", ":"))
    return "sha256:" + hashlib.sha256(text.encode()).hexdigest()[:16]


def summary() -> dict[str, Any]:
    """What the welcome says about the body model: the digest and the names a client uses."""
    return {
        "model": "ERS-7",
        "digest": digest(),
        "joints": [j.name for j in ers7.JOINTS],
        "leds": [d.name for d in ers7.LEDS],
        "sensors": [s.name for s in ers7.SENSORS],
        "buttons": [b.name for b in ers7.BUTTONS],
        "camera": [ers7.CAMERA.width, ers7.CAMERA.height, ers7.CAMERA.fps],
        "microphone": [ers7.MICROPHONE.rate, ers7.MICROPHONE.channels, ers7.MICROPHONE.bits],
        "cycle": ers7.TIMING.cycle,
    }

"""The conformance suite (aibo_driver/conformance) passes through ``aibo serve`` -> ``link://``.

``aibo serve`` runs as users run it (its own process, the real CLI) on a lockstep emulator, and
the suite runs in a second pytest process with ``--robot link://...``, exactly the command a
user types. Tests that need the robot's own URBI server or an emulator to restart must skip,
saying so; every other test must pass.
"""

from __future__ import annotations

import os
import subprocess
import sys
import xml.etree.ElementTree as ET
from collections.abc import Iterator

import pytest

from aibo_driver.conformance.conftest import NEEDS
from tests.link.serving import ROOT, aibo_serve


@pytest.fixture
def served_url() -> Iterator[str]:
    """``aibo serve emulator://?lockstep=1`` on ephemeral loopback ports; stopped after."""
    with aibo_serve("emulator://?lockstep=1&seed=7") as (_, url):
        yield url


@pytest.mark.timeout(330)  # the subprocess's own 300 s, plus starting the server
def test_the_conformance_suite_passes_over_link(served_url, tmp_path):
    report = tmp_path / "report.xml"
    run = subprocess.run(
        [
            sys.executable,
            "-m",
            "pytest",
            "aibo_driver/conformance",
            "--robot",
            served_url,
            "-q",
            "-p",
            "no:cacheprovider",
            f"--junitxml={report}",
        ],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=300,
        env={**os.environ, "PYTHONPATH": str(ROOT)},
    )
    assert run.returncode == 0, run.stdout[-4000:] + run.stderr[-2000:]
    passed, skipped, script_forms = [], {}, 0
    for case in ET.parse(report).iter("testcase"):
        name = case.get("name")
        skip = case.find("skipped")
        assert case.find("failure") is None and case.find("error") is None, name
        if skip is None:
            passed.append(name)
        else:
            skipped[name] = skip.get("message", "")
            # URBI script forms, raw on the robot's own socket: never for link://, by design
            script_forms += case.get("classname", "").endswith("conformance.test_script")
    reasons = {why.format(scheme="link") for _, why in NEEDS.values()}
    assert all(any(r in m for r in reasons) for m in skipped.values()), skipped
    # What link:// must do like any robot: streams, devices, motion, e-stop, the speaker.
    for wanted in (
        "test_estop_latches_until_released",
        "test_command_expiry_stops_a_walk",
        "test_microphone_is_continuous_over_many_chunks",
        "test_sensor_frames_come_every_work_cycle",
        "test_an_upload_reports_its_duration_at_any_rate",
        "test_the_driver_keeps_the_kernel_id",
        "test_format_and_resolution_decode_to_the_right_size[jpeg-0]",
    ):
        assert wanted in passed, f"{wanted} did not pass over link://"
    assert len(passed) > 3 * (len(skipped) - script_forms)

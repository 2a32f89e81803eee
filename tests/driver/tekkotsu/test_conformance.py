"""``aibo check tekkotsu://...`` against ``aibo emulator --firmware tekkotsu`` (a child process
at a free port offset, in lockstep), as a user runs both: every test passes or skips saying
what Tekkotsu lacks."""

from __future__ import annotations

import subprocess
import sys

import pytest

from aibo_driver.conformance.conftest import NEEDS
from tests.driver.tekkotsu.test_backend import _free_offset
from tests.driver.test_cli import ROOT, aibo

pytestmark = pytest.mark.timeout(120)


@pytest.fixture
def tekkotsu_url():
    """``python -m emulator.cli --firmware tekkotsu --lockstep`` at a free port offset."""
    offset = _free_offset()
    child = subprocess.Popen(
        [sys.executable, "-m", "emulator.cli", "--firmware", "tekkotsu", "--lockstep",
         "--port-offset", str(offset), "--seed", "7", "--print-port", "--exit-on-eof", "-q"],
        cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        line = child.stdout.readline()  # once every server can be reached
        ports = dict(item.split("=") for item in line.split()[1:])
        assert line.startswith("tekkotsu ") and ports, line
        yield f"tekkotsu://127.0.0.1:{ports['controller_gui']}?lockstep=1"
    finally:
        child.stdin.close()
        child.wait(10)


def test_aibo_check_passes_on_tekkotsu(tekkotsu_url):
    out = aibo("check", tekkotsu_url, timeout=110)
    assert out.returncode == 0, out.stdout[-4000:] + out.stderr[-2000:]
    reasons = {why.format(scheme="tekkotsu") for _, why in NEEDS.values()}
    skipped = [line for line in out.stdout.splitlines() if " SKIP " in line]
    assert skipped and all(any(r in line for r in reasons) for line in skipped), skipped
    for wanted in (
        "motion: test_a_joint_moves_to_its_target_and_reads_back",
        "motion: test_estop_latches_until_released",
        "camera: test_format_and_resolution_decode_to_the_right_size[YCbCr-2]",
        "microphone: test_microphone_is_continuous_over_many_chunks",
        "devices: test_the_sensor_stream_agrees_with_direct_reads",
    ):
        (line,) = [line for line in out.stdout.splitlines() if line.startswith(wanted + " ")]
        assert " PASS " in line, line
    assert " 0 failed, 0 errors" in out.stdout

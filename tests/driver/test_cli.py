"""`aibo check` and `aibo status`, run as a user would (in a fresh process)."""

import re
import socket
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
RUNNER = """
import argparse, sys
from aibo_driver import cli
parser = argparse.ArgumentParser(prog="aibo")
sub = parser.add_subparsers(dest="command", required=True)
cli.add_check_parser(sub)
cli.add_status_parser(sub)
args = parser.parse_args(sys.argv[1:])
sys.exit(cli.run_check(args) if args.command == "check" else cli.run_status(args))
"""


def aibo(*argv, timeout=60):
    return subprocess.run(
        [sys.executable, "-c", RUNNER, *argv], cwd=ROOT, capture_output=True, text=True,
        timeout=timeout,
    )  # fmt: skip


def closed_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_status_prints_live_figures():
    out = aibo("status", "emulator://?lockstep=1", "--seconds", "0.5", "--pings", "5")
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "kernel    URBI Kernel version 1.0" in text
    assert "camera    jpeg 208x160" in text and "fps" in text and "frame age median" in text
    assert "RTT median" in text and "0 malformed" in text
    assert "joints    (deg) legLF1" in text


def test_status_of_a_tekkotsu_robot():
    out = aibo("status", "emulator://?firmware=tekkotsu&lockstep=1", "--seconds", "0.5",
               "--pings", "5")  # fmt: skip
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "kernel id Tekkotsu" in text and "kernel    Tekkotsu ControllerGUI menu" in text
    assert "camera    jpeg 208x160" in text and "0 malformed" in text
    assert "joints    (deg) legLF1" in text and "audio     31.2 chunks/s, 0 missing" in text


def test_status_of_a_real_time_tekkotsu_robot_before_its_clock_is_known():
    # The clock-seeding pings go out before the first WorldState, so for ~2 s no ping has met
    # the robot's clock: the offset is unknown, not a crash.
    out = aibo("status", "emulator://?firmware=tekkotsu", "--seconds", "0.5", "--pings", "2")
    assert out.returncode == 0, out.stderr
    assert re.search(r"^clock     real time; robot time [\d.]+ s; offset (\?|[+-][\d.]+ s);",
                     out.stdout, re.MULTILINE), out.stdout


def test_status_of_an_unreachable_robot_says_what_to_check():
    out = aibo("status", f"urbi://127.0.0.1:{closed_port()}")
    assert out.returncode == 1
    assert "cannot connect" in out.stderr and "powered" in out.stderr


def test_check_prints_a_pass_fail_table():
    out = aibo("check", "emulator://?lockstep=1", "-k", "test_session")
    assert out.returncode == 0, out.stdout + out.stderr
    assert "session: test_banner_lines_are_tagged_start_then_an_ident_line" in out.stdout
    assert "PASS" in out.stdout and "3 passed, 0 failed, 0 errors" in out.stdout


def test_check_of_an_unreachable_robot_fails_with_reasons():
    out = aibo("check", f"urbi://127.0.0.1:{closed_port()}", "-k", "test_session")
    assert out.returncode == 1
    assert "ERROR" in out.stdout and "cannot connect" in out.stdout

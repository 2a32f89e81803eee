"""The ``aibo`` command answers ``--help`` and usage errors without loading the heavy packages.

Each case builds the parser in a fresh interpreter, exactly as ``aibo ARGS`` does, and reports
which of the watched packages got imported; counting modules, not seconds, keeps the test
steady on a loaded machine.
"""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXTRAS = ("matplotlib", "gymnasium", "sounddevice", "pytest")  # the optional extras' packages
HEAVY = ("cv2", "zmq", "mcap")  # core, but slow to import and only needed to run a command
WATCHED = (*EXTRAS, *HEAVY, "numpy")
PROBE = f"""
import json, sys
from aibo_cli import _build_parser
argv = sys.argv[1:]
try:
    _build_parser(argv).parse_args(argv)
except SystemExit as exit_:
    code = exit_.code
print("\\nLOADED " + json.dumps([m for m in {WATCHED!r} if m in sys.modules]))
"""


def loaded(*argv: str) -> list[str]:
    out = subprocess.run(
        [sys.executable, "-c", PROBE, *argv], cwd=ROOT, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.rpartition("LOADED ")[2])


def test_help_loads_nothing_heavy():
    assert loaded("--help") == []


# The chosen command's module is imported whatever follows it, so one usage error per command
# covers its --help too.
@pytest.mark.parametrize("command", ["experiment", "plot", "demo", "check", "status", "record"])
def test_light_commands_parse_without_opencv_zmq_or_extras(command):
    # numpy may come with the brain's or the driver's package; nothing else may.
    assert set(loaded(command, "--bad")) <= {"numpy"}


@pytest.mark.parametrize(
    "command", ["emulator", "serve", "keys", "tone", "listen", "say"]
)  # fmt: skip
def test_no_command_imports_an_extra_to_parse(command):
    assert not set(loaded(command, "--help")) & set(EXTRAS)

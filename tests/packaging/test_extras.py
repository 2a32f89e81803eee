"""Without an extra's package, its feature raises MissingExtra naming the pip install.

Each case hides the package in a fresh interpreter (``sys.modules[name] = None`` makes its
import fail as if it were not installed) and uses the feature as a user would.
"""

import pickle
import subprocess
import sys
from pathlib import Path

import pytest

from protocols.errors import PersistentError
from protocols.extras import MissingExtra

ROOT = Path(__file__).resolve().parents[2]


def without(package: str, code: str, *argv: str) -> subprocess.CompletedProcess:
    script = f"import sys\nsys.modules[{package!r}] = None\n{code}"
    return subprocess.run(
        [sys.executable, "-c", script, *argv], cwd=ROOT, capture_output=True, text=True,
        timeout=60,
    )  # fmt: skip


RAISES = """
from protocols.extras import MissingExtra
try:
    {call}
except MissingExtra as err:
    assert isinstance(err, ImportError) and err.name == {package!r}, err
    print(err)
else:
    raise SystemExit("no MissingExtra")
"""


@pytest.mark.parametrize(
    ("package", "extra", "call"),
    [
        ("gymnasium", "gym", "import aibo_driver.gym.env"),
        ("gymnasium", "gym", "import brain.playroom2004"),
        ("matplotlib", "plots", "import brain.aibo.plots"),
        ("sounddevice", "audio", "from aibo_driver.pcaudio import sound; sound.sounddevice()"),
    ],
)
def test_a_missing_package_names_its_extra(package, extra, call):
    out = without(package, RAISES.format(call=call, package=package))
    assert out.returncode == 0, out.stdout + out.stderr
    assert f"pip install 'aibo-imrl[{extra}]'" in out.stdout


MAIN = "import sys, aibo_cli\nsys.exit(aibo_cli.main(sys.argv[1:]))"


def test_aibo_plot_without_matplotlib_says_which_extra(tmp_path):
    out = without("matplotlib", MAIN, "plot", str(tmp_path))
    assert out.returncode == 2
    assert "aibo plot:" in out.stderr and "pip install 'aibo-imrl[plots]'" in out.stderr


def test_experiments_without_matplotlib_skip_their_figures_and_say_why(tmp_path):
    # What `aibo demo` and `aibo experiment all` do after the results are written.
    code = (
        "import sys\nfrom pathlib import Path\nfrom brain.aibo.cli import write_plots\n"
        "assert write_plots(Path(sys.argv[1]), indent='  ') == []"
    )
    out = without("matplotlib", code, str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert out.stderr.startswith("  no plots: ") and "aibo-imrl[plots]" in out.stderr


def test_aibo_check_without_pytest_says_which_extra():
    out = without("pytest", MAIN, "check", "emulator://")
    assert out.returncode == 2
    assert "aibo check:" in out.stderr and "pip install 'aibo-imrl[check]'" in out.stderr


def test_aibo_tone_without_sounddevice_says_which_extra():
    out = without("sounddevice", MAIN, "tone", "--seconds", "0.1")
    assert out.returncode == 2
    assert "aibo tone:" in out.stderr and "pip install 'aibo-imrl[audio]'" in out.stderr
    assert "Traceback" not in out.stderr


def test_missing_extra_is_persistent_an_import_error_and_pickles():
    err = MissingExtra("gym", "gymnasium", "aibo_driver.gym")
    assert isinstance(err, PersistentError) and isinstance(err, ImportError)
    back = pickle.loads(pickle.dumps(err))
    assert (back.extra, back.package, back.feature, back.name) == (
        "gym", "gymnasium", "aibo_driver.gym", "gymnasium")
    assert str(back) == str(err)

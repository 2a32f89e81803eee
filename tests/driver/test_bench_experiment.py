"""bench/bench_experiment.py --base: the same experiment on this tree and on a git revision."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent.parent
BENCH = ROOT / "bench" / "bench_experiment.py"
CODE_DIRS = ("protocols", "emulator", "aibo_driver", "brain", "aibo_cli")


def _git(*argv: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(["git", "-C", str(ROOT), *argv], capture_output=True, text=True)


@pytest.fixture()
def repo() -> None:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("needs git and the project's repository")
    if _git("rev-parse", "--verify", "HEAD").returncode != 0:
        pytest.skip("the repository has no HEAD")


def test_sweep_needs_a_base() -> None:
    done = subprocess.run([sys.executable, str(BENCH), "--sweep", "1"], capture_output=True,
                          text=True, timeout=60)
    assert done.returncode == 2 and "--sweep compares two trees" in done.stderr, done.stderr


def test_side_by_side_against_head(repo: None) -> None:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    done = subprocess.run(
        [sys.executable, str(BENCH), "--base", "HEAD", "--minutes", "0.1", "--repeats", "1",
         "--sweep", "0.05"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=240,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    out = done.stdout
    digests = {}
    for side in ("new", "base"):
        line = re.search(rf"^{side} *: CPU median ([\d.]+) ms per robot s \(emulator ([\d.]+), "
                         rf"driver\+brain ([\d.]+)\); robot/wall median ([\d.]+)x; events (\w+)$",
                         out, re.MULTILINE)
        assert line is not None, out
        cpu, emulator, driver, speed = (float(g) for g in line.groups()[:4])
        assert cpu > 0 and emulator > 0 and driver > 0 and speed > 0, out
        assert abs(cpu - emulator - driver) < 0.2, out  # the split adds up
        digests[side] = line.group(5)
    assert re.search(r"^base/new: CPU [\d.]+ \(emulator [\d.]+, driver\+brain [\d.]+\)", out,
                     re.MULTILINE), out
    for side in ("new", "base"):  # --sweep: the researcher's command timed on each tree
        assert re.search(rf"^{side} *: aibo experiment 1 --seeds 4 --jobs 2 --minutes 0.05: "
                         r"[\d.]+ wall s, [\d.]+ CPU s$", out, re.MULTILINE), out
    assert re.search(r"^sweep base/new: wall [\d.]+, CPU [\d.]+$", out, re.MULTILINE), out
    clean = not _git("status", "--porcelain", "--", *CODE_DIRS).stdout.strip()
    if clean:  # HEAD's code is this tree's: the very same run
        assert digests["new"] == digests["base"], out
        assert "events: the same run on both sides" in out, out
    # the temporary worktree is gone
    listed = _git("worktree", "list", "--porcelain").stdout
    assert "bench-base-" not in listed, listed

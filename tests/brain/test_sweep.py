"""Sweeps (brain.aibo.sweep, aibo experiment): parameter settings, the plan's dependencies, runs
skipped when there and refused when another configuration's, a failed run reported while the
sweep goes on, a sweep SIGKILLed midway resumed to the same results, and the same runs on a real
local Ray (loopback) as on the process pool: lockstep runs are deterministic per seed."""

from __future__ import annotations

import hashlib
import importlib.util
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from brain.aibo import cli
from brain.aibo.experiments import ExperimentError
from brain.aibo.sweep import (
    LocalPool,
    Run,
    SweepError,
    parameters,
    parse_settings,
    plan,
    run_sweep,
)

pytestmark = pytest.mark.timeout(180)

ROOT = Path(__file__).resolve().parents[2]
SEEDS = [0, 1, 2, 3]
MINUTES = 1.0  # 60 robot s a run


def digest(run_dir: Path) -> str:
    """The run's events (as bench_experiment's digest: all but the header) and metrics."""
    events = (run_dir / "events.jsonl").read_bytes().partition(b"\n")[2]
    metrics = json.loads((run_dir / "results.json").read_text())["metrics"]
    return hashlib.sha256(events + json.dumps(metrics, sort_keys=True).encode()).hexdigest()


def digests(root: Path) -> dict[int, str]:
    return {s: digest(root / f"seed_{s}") for s in SEEDS}


def same_summary(a: Path, b: Path) -> None:
    sa, sb = (json.loads((p / "summary.json").read_text()) for p in (a, b))
    for s in (sa, sb):  # wall-clock figures differ from run to run
        del s["per_seed"]["robot_per_wall"], s["metrics"]["robot_per_wall"]
    assert sa == sb


HAVE_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(not HAVE_RAY, reason="Ray (the [cluster] extra) is not installed")


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Four 60 robot s runs of experiment 1, uninterrupted: on a local Ray started for the sweep
    (loopback only, stopped after it), or where Ray is not installed on two local processes.
    The kill-and-resume test makes the same runs on the process pool and compares."""
    out = tmp_path_factory.mktemp("reference")
    sweep = plan("1", out, SEEDS, minutes=MINUTES)
    if HAVE_RAY:
        import ray

        from brain.aibo.sweep import RayCluster

        saved = os.environ.pop("RAY_ADDRESS", None)
        try:
            cluster = RayCluster("auto", cpus=2)
            assert cluster.slots == 2 and ray.is_initialized()
            result = run_sweep(sweep, cluster)
            assert not ray.is_initialized()  # stopped after the sweep
        finally:
            if saved is not None:
                os.environ["RAY_ADDRESS"] = saved
    else:
        result = run_sweep(sweep, LocalPool(2))
    assert not result.failed and result.skipped == 0
    return out


# ----------------------------------------------------------------------------- settings


def test_settings_expand_to_the_product_with_the_real_parameter_names() -> None:
    settings = parse_settings(["learner.alpha=0.1,0.3", "imrl.gamma=0.9,0.95"])
    assert settings == [
        (("imrl.alpha", 0.1), ("imrl.gamma", 0.9)), (("imrl.alpha", 0.1), ("imrl.gamma", 0.95)),
        (("imrl.alpha", 0.3), ("imrl.gamma", 0.9)), (("imrl.alpha", 0.3), ("imrl.gamma", 0.95))]
    assert parse_settings([]) == [()]
    assert parse_settings(["thresholds.ball_pixels=3000", "tune_ball=false",
                           "imrl.max_option_steps=none,5"]) == [
        (("thresholds.ball_pixels", 3000.0), ("tune_ball", False), ("imrl.max_option_steps", n))
        for n in (None, 5)]
    assert {"imrl.alpha", "decision_cost", "thresholds.sound_db"} <= set(parameters())


@pytest.mark.parametrize(("spec", "match"), [
    ("imrl.alfa=0.1", r"unknown parameter 'imrl.alfa'; known: .*imrl\.alpha"),
    ("imrl.alpha", "NAME=V1,V2"),
    ("imrl.alpha=", "NAME=V1,V2"),
    ("imrl.alpha=fast", "'fast' is not float"),
    ("imrl.alpha=2.0", r"alpha must be in \(0, 1\]"),
    ("imrl.intrinsic=false", "the experiment sets it"),
    ("tune_ball=maybe", "is not a bool"),
    ("ball_bounds=1", "unknown parameter"),  # a pair, not a scalar to sweep
])
def test_a_bad_setting_is_a_clear_error(spec: str, match: str) -> None:
    with pytest.raises(ExperimentError, match=match):
        parse_settings([spec])
    with pytest.raises(ExperimentError, match="given twice"):
        parse_settings(["imrl.alpha=0.1", "learner.alpha=0.3"])


def test_all_is_one_plan_with_experiment_3_after_its_experiment_2_run(tmp_path: Path) -> None:
    sweep = plan("all", tmp_path, [0, 1], minutes=1.0, settings=parse_settings(
        ["imrl.alpha=0.1,0.3"]))
    runs = {r.name: r for r in sweep.runs}
    exp3 = runs["imrl.alpha=0.3/exp3/seed_1"]
    assert exp3.needs == ("imrl.alpha=0.3/exp2/seed_1",) and exp3.options == exp3.needs[0]
    assert exp3.overrides == (("imrl.alpha", 0.3),)
    study = runs["imrl.alpha=0.1/lighting/seed_0"]
    assert study.experiment == "lighting" and [runs[n].light for n in study.needs] == [
        "bright", "dim"]
    order = [r.name for r in sweep.runs]
    assert all(order.index(n) < order.index(r.name) for r in sweep.runs for n in r.needs)
    assert set(sweep.groups) == {f"imrl.alpha={a}/{e}" for a in (0.1, 0.3)
                                 for e in ("exp1", "exp2", "exp3", "lighting")}
    with pytest.raises(ExperimentError, match="a seed is given twice"):
        plan("1", tmp_path, [0, 0])
    with pytest.raises(ExperimentError, match="options-from"):
        plan("3", tmp_path, [0])


def test_all_can_leave_experiments_out(tmp_path: Path) -> None:
    """An ablation of a change to learned options needs no experiment-1 runs (it has none)."""
    sweep = plan("all", tmp_path, [0], minutes=1.0, without=["1", "lighting"],
                 settings=parse_settings(["imrl.interrupt_options=true"]))
    assert {r.name for r in sweep.runs} == {"imrl.interrupt_options=true/exp2/seed_0",
                                            "imrl.interrupt_options=true/exp3/seed_0"}
    assert sweep.spec["without"] == ["1", "lighting"]
    assert "without" not in plan("all", tmp_path, [0]).spec  # a whole sweep's spec as before
    out = tmp_path / "only1"
    assert cli.main(["all", "--seeds", "1", "--minutes", "0.1", "--out", str(out), "--without",
                     "2", "--without", "3", "--without", "lighting"]) == 0
    assert sorted(p.name for p in out.iterdir() if p.is_dir()) == ["exp1"]
    for bad, match in ((dict(which="1", without=["3"]), "only `all`"),
                       (dict(which="all", without=["4"]), "unknown experiments"),
                       (dict(which="all", without=["2"]), "leave out both")):
        with pytest.raises(ExperimentError, match=match):
            plan(bad["which"], tmp_path, [0], without=bad["without"])


# ----------------------------------------------------------------------------- the runner


def test_a_finished_sweep_is_skipped_and_another_configuration_refused(
    reference: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    before = {s: (reference / f"seed_{s}").stat().st_ino for s in SEEDS}
    result = run_sweep(plan("1", reference, SEEDS, minutes=MINUTES), LocalPool(2))
    assert result.skipped == len(SEEDS) and not result.failed
    assert {s: (reference / f"seed_{s}").stat().st_ino for s in SEEDS} == before
    on_disk = json.loads((reference / "seed_2" / "results.json").read_text())
    assert on_disk["sweep"]["config"]["seed"] == 2 and len(on_disk["sweep"]["key"]) == 16
    with pytest.raises(SweepError, match=r"another sweep \(minutes: 1.0; this one has minutes: 2"):
        run_sweep(plan("1", reference, SEEDS, minutes=2.0))
    from brain.aibo import sweep as sweep_module

    monkeypatch.setattr(sweep_module, "code_revision", lambda: "0.1.0+another")
    with pytest.raises(SweepError, match="code"):
        run_sweep(plan("1", reference, SEEDS, minutes=MINUTES))
    assert {s: (reference / f"seed_{s}").stat().st_ino for s in SEEDS} == before


class Recorder:
    """A Display that keeps what it is told."""

    def __init__(self) -> None:
        self.done: list[str] = []
        self.failures: list[tuple[Run, str]] = []
        self.updates: list[tuple] = []

    def update(self, *args: Any) -> None:
        self.updates.append(args)

    def finished(self, run: Run, results: dict[str, Any]) -> None:
        self.done.append(run.name)

    def failed(self, run: Run, reason: str) -> None:
        self.failures.append((run, reason))


def test_a_failed_run_is_reported_with_its_seed_and_traceback_and_the_sweep_goes_on(
    reference: Path, tmp_path: Path,
) -> None:
    options = tmp_path / "options"
    for seed, text in ((0, (reference / "seed_0" / "options.json").read_text()),
                       (1, "{not json")):
        (options / f"seed_{seed}").mkdir(parents=True)
        (options / f"seed_{seed}" / "options.json").write_text(text)
    shown = Recorder()
    result = run_sweep(plan("3", tmp_path / "out", [0, 1], minutes=0.2, options_from=options),
                       LocalPool(1), shown)
    assert list(result.failed) == ["seed_1"] and shown.done == ["seed_0"]
    run, reason = shown.failures[0]
    assert run.seed == 1 and "Traceback" in reason and "cannot load options" in reason
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["seeds"] == [0] and "cannot load options" in summary["failed"]["1"]
    assert not (tmp_path / "out" / "seed_1").exists()  # no half-made run under its name
    assert shown.updates[-1][:4] == (1, 0, 1, 2)  # done, running, failed, of
    # A re-run makes the failed run again, and only it.
    again = run_sweep(plan("3", tmp_path / "out", [0, 1], minutes=0.2, options_from=options),
                      LocalPool(1))
    assert again.skipped == 1 and list(again.failed) == ["seed_1"]


def test_a_setting_whose_every_run_failed_still_gets_its_summary(tmp_path: Path) -> None:
    options = tmp_path / "options" / "seed_1"
    options.mkdir(parents=True)
    (options / "options.json").write_text("{not json")
    result = run_sweep(plan("3", tmp_path / "out", [1], minutes=0.2,
                            options_from=tmp_path / "options",
                            settings=parse_settings(["imrl.alpha=0.1,0.3"])), LocalPool(1))
    assert sorted(result.failed) == ["imrl.alpha=0.1/seed_1", "imrl.alpha=0.3/seed_1"]
    for alpha in ("0.1", "0.3"):
        summary = json.loads((tmp_path / "out" / f"imrl.alpha={alpha}" / "summary.json")
                             .read_text())
        assert summary["seeds"] == [] and "cannot load options" in summary["failed"]["1"]


def test_all_runs_experiment_3_after_2_and_the_lighting_study_from_its_own_start(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    out = tmp_path / "all"
    assert cli.main(["all", "--seeds", "1", "--minutes", "0.2", "--jobs", "2", "--out",
                     str(out), "--set", "imrl.alpha=0.3"]) == 0
    printed = capsys.readouterr().out
    setting = out / "imrl.alpha=0.3"
    assert "acceptance [imrl.alpha=0.3]" in printed and printed.count("[PASS]") + printed.count(
        "[FAIL]") == 5
    exp3 = json.loads((setting / "exp3" / "seed_0" / "results.json").read_text())
    assert exp3["options_from"] == "imrl.alpha=0.3/exp2/seed_0"
    assert exp3["sweep"]["setting"] == {"imrl.alpha": 0.3} and exp3["config"]["imrl"]["alpha"] \
        == 0.3
    # The lighting study's runs start at the middle of the climber's range (E6), experiment 2
    # at A9's start: two configurations, two runs.
    bright = json.loads((setting / "lighting" / "seed_0" / "bright" / "results.json").read_text())
    assert bright["config"]["thresholds"]["ball_pixels"] == 6250.0
    assert bright["sweep"]["setting"] == {"imrl.alpha": 0.3, "thresholds.ball_pixels": 6250.0}
    assert exp3["config"]["thresholds"]["ball_pixels"] == 4000.0
    study = json.loads((setting / "lighting" / "seed_0" / "results.json").read_text())
    assert set(study["final_ball_threshold"]) == {"bright", "dim"}
    summary = json.loads((setting / "exp1" / "summary.json").read_text())
    assert summary["setting"] == {"imrl.alpha": 0.3} and summary["seeds"] == [0]
    # A setting that names the start itself: the lighting study's bright run is experiment 2's
    # (one configuration, one run: made once, copied).
    assert cli.main(["all", "--seeds", "1", "--minutes", "0.2", "--jobs", "2", "--out",
                     str(tmp_path / "same"), "--set", "thresholds.ball_pixels=5000"]) == 0
    same = tmp_path / "same" / "thresholds.ball_pixels=5000.0"
    assert digest(same / "lighting" / "seed_0" / "bright") == digest(same / "exp2" / "seed_0")


def test_the_progress_line_on_a_terminal_and_quiet_off_one() -> None:
    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    run = Run("seed_3", "1", 3, 1.0)
    for stream in (Terminal(), io.StringIO()):
        shown = cli.SweepProgress(stream)
        shown.update(1, 2, 0, 4, 60.0, 120.0)
        shown.finished(run, {"metrics": {"successes": 2}})
        shown.failed(run, "Traceback (most recent call last):\nBoom: it broke\n")
        shown.close()
        text = stream.getvalue()
        assert "run seed_3 (experiment 1, seed 3) failed" in text and "Boom: it broke" in text
        if isinstance(stream, Terminal):
            assert "seed_3: successes=2" in text and "robot s/wall s" in text and "ETA" in text
            assert "2 running, 1 failed" in text or "2 running, 0 failed" in text
        else:
            assert "successes=2" not in text and "ETA" not in text


# ----------------------------------------------------------------------------- kill, resume


def _sweep_command(out: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "brain.aibo.cli", "1", "--seeds", str(len(SEEDS)),
            "--minutes", str(MINUTES), "--out", str(out), *extra]


def _env() -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(ROOT), env.get("PYTHONPATH")) if p)
    return env


def _processes_writing(out: Path) -> list[int]:
    """Processes whose command line names ``out`` (the sweep and its workers)."""
    pids = []
    for proc in Path("/proc").glob("[0-9]*"):
        try:
            if str(out).encode() in (proc / "cmdline").read_bytes():
                pids.append(int(proc.name))
        except OSError:
            continue
    return pids


def _kill_after_half(out: Path, *extra: str) -> None:
    """Start the sweep, SIGKILL it once half its runs are there; its workers die with it."""
    proc = subprocess.Popen(_sweep_command(out, *extra), env=_env(), cwd=ROOT,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while len(list(out.glob("seed_*/results.json"))) < len(SEEDS) // 2:
            assert proc.poll() is None, "the sweep ended before it was killed"
            assert time.monotonic() < deadline
            time.sleep(0.1)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    deadline = time.monotonic() + 20
    while _processes_writing(out) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _processes_writing(out), "a worker outlived its killed sweep"


def test_a_sweep_killed_midway_resumes_to_the_same_results(
    reference: Path, tmp_path: Path,
) -> None:
    """On the process pool, SIGKILLed after two of four runs and run again: the rest only, and
    the runs and summary of the uninterrupted reference (made on Ray where it is installed)."""
    out = tmp_path / "killed"
    _kill_after_half(out, "--jobs", "2")
    finished = {p.parent.name: p.parent.stat().st_ino for p in out.glob("seed_*/results.json")}
    assert len(finished) < len(SEEDS)
    resumed = subprocess.run(_sweep_command(out, "--jobs", "2"), env=_env(), cwd=ROOT,
                             capture_output=True, text=True, timeout=150)
    assert resumed.returncode == 0, resumed.stderr
    # The runs made before the kill were kept, not made again; the half-made ones are gone.
    assert {n: (out / n).stat().st_ino for n in finished} == finished
    assert not list(out.glob(".*.tmp-*"))
    assert digests(out) == digests(reference)
    same_summary(out, reference)


# ----------------------------------------------------------------------------- Ray

def test_without_ray_a_cluster_sweep_names_the_extra(tmp_path: Path) -> None:
    hidden = ("import sys\nsys.modules['ray'] = None\nfrom brain.aibo import cli\n"
              "sys.exit(cli.main(sys.argv[1:]))")
    out = subprocess.run([sys.executable, "-c", hidden, "1", "--minutes", "0.1", "--out",
                          str(tmp_path / "x"), "--cluster", "auto"], env=_env(), cwd=ROOT,
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert "--cluster needs ray" in out.stderr and "pip install 'aibo-imrl[cluster]'" in out.stderr


@needs_ray
def test_the_reference_sweep_ran_on_a_local_ray(reference: Path) -> None:
    """With Ray installed the reference was made on it (and the pool's runs of the kill-and-resume
    test equal its runs); this only says so, or says why not."""
    import ray

    assert not ray.is_initialized()
    assert json.loads((reference / "sweep.json").read_text())["seeds"] == SEEDS

"""Sweeps: many runs of the paper's experiments (seeds x parameter settings), on a local process
pool or a Ray cluster, resumable, with one progress display.

A sweep (:class:`Sweep`, made by :func:`plan`) is a list of :class:`Run` s, each with its
directory under the sweep's root, and the steps that depend on others: experiment 3 needs the
options of the matching experiment-2 run, a lighting study combines a bright and a dim
experiment-2 run. :func:`run_sweep` hands the runs whose dependencies are done to an executor
(:class:`LocalPool`: in this process with one job, else a process pool; :class:`RayCluster`:
Ray's own task API) and writes each run's directory atomically: the run is made under a
temporary name and renamed into place once its ``results.json`` is written, so a directory with
that name is a finished run. Each ``results.json`` holds the run's key (a hash of its
configuration and of the code that made it, :func:`code_revision`): a re-run of the same sweep
skips the runs that are there, so a killed sweep (SIGINT, SIGKILL) loses only the runs in
flight, and a sweep of another configuration into the same directory is refused
(:class:`SweepError`) before anything runs. On the default emulator (lockstep, one seed gives
one run) two runs of one configuration are made once and copied (e.g. the lighting study's
bright runs are experiment 2's when a setting gives both one start threshold).

Layout under the root: ``seed_<S>/`` per seed and ``summary.json`` (``aibo experiment 1``);
``exp1/``, ``exp2/``, ``exp3/``, ``lighting/`` (``all``); with parameter settings
(``--set imrl.alpha=0.1,0.3``) one directory per setting, named by it, holding that layout;
``sweep.json`` (what the sweep is) at the root. What crosses the network to a Ray worker: the
run's arguments, experiment 2's ``options.json`` for an experiment-3 run; back: the run's three
files. Results land under the root on the machine that runs the sweep.
"""

from __future__ import annotations

import contextlib
import ctypes
import ctypes.util
import fcntl
import functools
import hashlib
import importlib.metadata
import importlib.util
import itertools
import json
import logging
import os
import shutil
import signal
import tempfile
import traceback
import uuid
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor
from concurrent.futures import wait as wait_futures
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, fields, is_dataclass, replace
from pathlib import Path
from typing import Any, Protocol

from brain.aibo.agent import AiboConfig, RunRecord
from brain.aibo.experiments import (
    EXPERIMENTS,
    OPTIONS,
    RESULTS,
    Attach,
    ExperimentError,
    check_run,
    lighting_result,
    lighting_start,
    options_path,
    robot_url,
    run_experiment,
    summarise,
    write_json,
)
from protocols.errors import BadArgument
from protocols.extras import MissingExtra

__all__ = [
    "Executor",
    "LocalPool",
    "Outcome",
    "RayCluster",
    "Run",
    "Sweep",
    "SweepError",
    "SweepResult",
    "Task",
    "code_revision",
    "execute",
    "executor_for",
    "parameters",
    "parse_settings",
    "plan",
    "run_seeds",
    "run_sweep",
    "setting_name",
    "with_overrides",
]

log = logging.getLogger(__name__)

SWEEP_FORMAT, SWEEP_FILE, SUMMARY, LOCK = "aibo-imrl-sweep", "sweep.json", "summary.json", ".lock"
#: ``--set`` names: ``learner.alpha`` is ``imrl.alpha`` (the IMRL learner's parameters).
ALIASES = {"learner": "imrl"}
#: What the experiment itself sets (config_for): a sweep over them would be silently undone.
FIXED = frozenset({"imrl.intrinsic", "imrl.salient_events"})
_LIGHTING_START = "thresholds.ball_pixels"  # the lighting study's own start (E6)
#: The packages whose code makes the results (their source is hashed into every run's key)...
CODE_PACKAGES = ("protocols", "emulator", "aibo_driver", "brain")
#: ... but for the modules that only run, show or draw them.
NOT_RESULTS = frozenset({"brain/aibo/sweep.py", "brain/aibo/cli.py", "brain/aibo/plots.py"})

Overrides = tuple[tuple[str, Any], ...]


class SweepError(ExperimentError):
    """A sweep cannot start or go on as asked: its directory holds another sweep's results, or
    another sweep is writing into it, or a worker runs other code. An
    :class:`~brain.aibo.experiments.ExperimentError` (so a ``ValueError``)."""


# ----------------------------------------------------------------------------- parameters


def parameters() -> dict[str, Any]:
    """Every name ``--set`` takes, with its default: the scalar fields of :class:`AiboConfig`
    and of its nested ones (``imrl.alpha``, ``thresholds.ball_pixels``, ``decision_cost``...)."""
    out: dict[str, Any] = {}

    def walk(obj: Any, prefix: str) -> None:
        for f in fields(obj):
            value = getattr(obj, f.name)
            if is_dataclass(value):
                walk(value, f"{prefix}{f.name}.")
            elif (value is None or isinstance(value, (bool, int, float, str))) and (
                    f"{prefix}{f.name}" not in FIXED):
                out[f"{prefix}{f.name}"] = value

    walk(AiboConfig(), "")
    return out


def _field_type(name: str) -> str:
    obj: Any = AiboConfig()
    *path, leaf = name.split(".")
    for part in path:
        obj = getattr(obj, part)
    return str(next(f.type for f in fields(obj) if f.name == leaf))


def _parse_value(name: str, text: str, default: Any) -> Any:
    """``text`` as the type of ``name``'s default; raises :class:`ExperimentError` if it is not."""
    low = text.strip().lower()
    if low == "none" and "None" in _field_type(name):
        return None
    try:
        if isinstance(default, bool):
            if low in ("true", "yes", "1"):
                return True
            if low in ("false", "no", "0"):
                return False
            raise ValueError(text)
        if isinstance(default, int):
            return int(text)
        if isinstance(default, float) or default is None:
            return float(text)
        return text.strip()
    except ValueError:
        kind = "a bool" if isinstance(default, bool) else type(default).__name__
        raise ExperimentError(f"--set {name}: {text!r} is not {kind}") from None


def _format_value(value: Any) -> str:
    if isinstance(value, bool) or value is None:
        return str(value).lower()
    return str(value)


def parse_settings(specs: Sequence[str]) -> list[Overrides]:
    """The parameter settings of ``--set NAME=V1,V2 ...``: the product of the values, each
    setting a tuple of ``(name, value)`` in the order given ([()] without specs).

    Raises :class:`ExperimentError` for a spec without ``=`` or values, an unknown name (the
    message lists the known ones), one the experiment itself sets, a name given twice or a value
    not of the parameter's type.
    """
    known = parameters()
    axes: list[list[tuple[str, Any]]] = []
    seen: set[str] = set()
    for spec in specs:
        name, eq, values = spec.partition("=")
        name = name.strip()
        head, dot, rest = name.partition(".")
        name = f"{ALIASES.get(head, head)}{dot}{rest}"
        if not eq or not values.strip():
            raise ExperimentError(f"--set takes NAME=V1,V2,..., got {spec!r}")
        if name in FIXED:
            raise ExperimentError(f"--set {name}: the experiment sets it (1 and 3 without "
                                  "intrinsic reward, 2 with the three salient events)")
        if name not in known:
            raise ExperimentError(f"--set: unknown parameter {name!r}; known: "
                                  + ", ".join(sorted(known)))
        if name in seen:
            raise ExperimentError(f"--set {name} is given twice")
        seen.add(name)
        axes.append([(name, _parse_value(name, v, known[name])) for v in values.split(",")])
    settings = [tuple(s) for s in itertools.product(*axes)]
    for setting in settings:
        with_overrides(AiboConfig(), setting)  # a value out of its range fails now, not mid-sweep
    return settings


def with_overrides(config: AiboConfig, overrides: Overrides) -> AiboConfig:
    """``config`` with each ``(dotted name, value)`` set. Raises :class:`ExperimentError` if a
    value is out of its parameter's range (the parameter's own check says which)."""
    for name, value in overrides:
        *path, leaf = name.split(".")

        def put(obj: Any, path: list[str], leaf: str = leaf, value: Any = value) -> Any:
            if not path:
                return replace(obj, **{leaf: value})
            return replace(obj, **{path[0]: put(getattr(obj, path[0]), path[1:])})

        try:
            config = put(config, path)
        except (BadArgument, TypeError) as err:
            raise ExperimentError(f"--set {name}={_format_value(value)}: {err}") from err
    return config


def setting_name(overrides: Overrides) -> str:
    """The directory (and the summary's label) of a setting: ``imrl.alpha=0.1,imrl.gamma=0.9``."""
    return ",".join(f"{n}={_format_value(v)}" for n, v in overrides)


# ----------------------------------------------------------------------------- the plan


@dataclass(frozen=True)
class Run:
    """One run of a sweep, or (``experiment == "lighting"``) the combination of a bright and a
    dim experiment-2 run (``needs``) into a lighting study's results, made where the sweep runs.

    ``name`` is its directory relative to the sweep's root. ``options``: experiment 3's options,
    the name of the experiment-2 run of this sweep that learns them (in ``needs``) or an
    options file outside the sweep.
    """

    name: str
    experiment: str
    seed: int
    minutes: float
    light: str = "bright"
    robot: str | None = None
    overrides: Overrides = ()
    options: str | None = None
    needs: tuple[str, ...] = ()


@dataclass(frozen=True)
class Sweep:
    """A planned sweep: its runs (dependencies before dependents), the summaries to write
    (``{directory: (experiment, setting, run names)}``) and what it is (``spec``, in
    ``sweep.json``; the seeds are not part of it, so a sweep can grow by seeds)."""

    root: Path
    runs: tuple[Run, ...]
    groups: dict[str, tuple[str, Overrides, tuple[str, ...]]]
    spec: dict[str, Any] = field(default_factory=dict)


def plan(
    which: str,
    out: str | os.PathLike[str],
    seeds: Sequence[int],
    *,
    minutes: float = 30.0,
    light: str = "bright",
    robot: str | None = None,
    options_from: str | os.PathLike[str] | None = None,
    settings: Sequence[Overrides] = ((),),
    without: Sequence[str] = (),
) -> Sweep:
    """The sweep of experiment ``which`` ("1", "2", "3", "lighting" or "all": 1, 2, 3 with 2's
    options and the lighting study) over ``seeds`` and parameter ``settings``; ``without``
    leaves experiments out of "all" (e.g. experiment 1 for a change to learned options, which
    cannot touch it: ``aibo ablation --shared 1`` then takes the baseline's).

    Raises :class:`ExperimentError` for an unknown experiment, no seeds or a bad one, minutes
    not > 0, a bad light, experiment 3 without ``options_from`` (or another with it), an
    ``options_from`` without options for a seed, or ``without`` that is not a part of "all"
    (or leaves out experiment 2 but not 3, whose options it learns).
    """
    if which not in (*EXPERIMENTS, "all"):
        raise ExperimentError(f"unknown experiment {which!r}; use one of {(*EXPERIMENTS, 'all')}")
    without = sorted(set(without))
    if without and which != "all":
        raise ExperimentError("only `all` leaves experiments out")
    if set(without) - set(EXPERIMENTS):
        raise ExperimentError(f"unknown experiments to leave out: {without}; use {EXPERIMENTS}")
    if "2" in without and "3" not in without:
        raise ExperimentError("experiment 3 needs experiment 2's options: leave out both")
    seeds = list(seeds)
    if not seeds:
        raise ExperimentError("no seeds to run")
    if len(set(seeds)) != len(seeds):
        raise ExperimentError(f"a seed is given twice: {seeds}")
    check_run(minutes, seeds)
    # 1 and 1.0 minutes, numpy and Python ints are one configuration (and one key)
    minutes, seeds = float(minutes), [int(s) for s in seeds]
    robot_url(robot, 0, light)  # checks the light
    if which == "3" and options_from is None:
        raise ExperimentError("experiment 3 needs the options of an experiment-2 run "
                              "(--options-from DIR)")
    if which != "3" and options_from is not None:
        raise ExperimentError("only experiment 3 preloads options")
    settings = list(settings) or [()]
    runs: list[Run] = []
    groups: dict[str, tuple[str, Overrides, tuple[str, ...]]] = {}
    for setting in settings:
        base = setting_name(setting) if setting != () else ""

        def add(experiment: str, sub: str, make: Callable[[int, str], list[Run]],
                setting: Overrides = setting, base: str = base) -> None:
            group = "/".join(p for p in (base, sub) if p)
            names = []
            for seed in seeds:
                name = "/".join(p for p in (group, f"seed_{seed}") if p)
                made = make(seed, name)
                runs.extend(replace(r, overrides=setting + r.overrides) for r in made)
                names.append(name)
            groups[group] = (experiment, setting, tuple(names))

        def one(experiment: str, exp_light: str = light, options: Callable[[int], str | None]
                = lambda seed: None) -> Callable[[int, str], list[Run]]:
            def make(seed: int, name: str) -> list[Run]:
                opts = options(seed)
                needs = (opts,) if opts is not None and not Path(opts).is_absolute() else ()
                return [Run(name, experiment, seed, minutes, exp_light, robot, options=opts,
                            needs=needs)]
            return make

        # E6: both lights start at the middle of the climber's range, unless the setting says.
        start: Overrides = () if any(n == _LIGHTING_START for n, _ in setting) else (
            (_LIGHTING_START, lighting_start(with_overrides(AiboConfig(), setting))),)

        def lighting(seed: int, name: str, start: Overrides = start) -> list[Run]:
            bright, dim = (Run(f"{name}/{li}", "2", seed, minutes, li, robot, overrides=start)
                           for li in ("bright", "dim"))
            return [bright, dim, Run(name, "lighting", seed, minutes, "bright", robot,
                                     needs=(bright.name, dim.name))]

        if which == "all":
            if "2" not in without:
                add("2", "exp2", one("2"))
            if "1" not in without:
                add("1", "exp1", one("1"))
            exp2 = "/".join(p for p in (base, "exp2") if p)
            if "3" not in without:
                add("3", "exp3", one("3", options=lambda seed, exp2=exp2: f"{exp2}/seed_{seed}"))
            if "lighting" not in without:
                add("lighting", "lighting", lighting)
        elif which == "lighting":
            add("lighting", "", lighting)
        elif which == "3":
            assert options_from is not None
            add("3", "", one("3", options=lambda seed: str(
                options_path(options_from, seed).resolve())))
        else:
            add(which, "", one(which))
    spec = {"format": SWEEP_FORMAT, "experiment": which, "minutes": minutes, "light": light,
            "robot": robot,
            "options_from": str(Path(options_from).resolve()) if options_from else None,
            "settings": [dict(s) for s in settings],
            **({"without": without} if without else {})}
    return Sweep(Path(out), tuple(runs), groups, spec)


# ----------------------------------------------------------------------------- keys


@functools.cache
def code_revision() -> str:
    """The revision of the code that makes results: the package version and a hash of the
    source of protocols, emulator, aibo_driver and brain (but for the sweep runner, the CLI and
    the plots, which make no result). Another revision's runs are another configuration's."""
    try:
        version = importlib.metadata.version("aibo-imrl")
    except importlib.metadata.PackageNotFoundError:
        version = "0"
    digest = hashlib.sha256()
    for package in CODE_PACKAGES:
        spec = importlib.util.find_spec(package)
        if spec is None or not spec.submodule_search_locations:
            continue
        top = Path(next(iter(spec.submodule_search_locations)))
        for path in sorted(top.rglob("*.py")):
            rel = f"{package}/{path.relative_to(top).as_posix()}"
            if rel in NOT_RESULTS:
                continue
            digest.update(rel.encode() + b"\0" + path.read_bytes() + b"\0")
    return f"{version}+{digest.hexdigest()[:12]}"


def _hash(data: Any) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]


def _run_config(run: Run, keys: dict[str, str]) -> dict[str, Any]:
    """What makes a run what it is (not where it lands): the key's input."""
    options = run.options
    if options is not None:
        options = (f"run:{keys[options]}" if options in keys else
                   "file:" + hashlib.sha256(Path(options).read_bytes()).hexdigest()[:16])
    return {"experiment": run.experiment, "seed": run.seed, "minutes": run.minutes,
            "light": run.light, "robot": robot_url(run.robot, run.seed, run.light),
            "overrides": {n: v for n, v in run.overrides}, "options": options,
            "needs": [keys[n] for n in run.needs] if run.experiment == "lighting" else []}


# ----------------------------------------------------------------------------- executing


@dataclass(frozen=True)
class Task:
    """What a worker gets: a run's arguments, experiment 2's options (bytes) for experiment 3,
    the sweep's code revision and key, and where to write (``workdir``; None: a scratch
    directory whose files come back in the :class:`Outcome`, as on a cluster)."""

    name: str
    experiment: str
    seed: int
    minutes: float
    light: str
    robot: str | None
    overrides: Overrides
    options: bytes | None
    options_label: str | None
    sweep: dict[str, Any]
    workdir: str | None = None


@dataclass(frozen=True)
class Outcome:
    """What a worker sends back: the results (None if the run failed, then ``error`` is its
    traceback) and, from a scratch directory, the run's files."""

    name: str
    results: dict[str, Any] | None
    error: str | None = None
    files: dict[str, bytes] | None = None


def execute(task: Task, progress: Callable[[float, RunRecord], None] | None = None,
            attach: Attach | None = None) -> Outcome:
    """Make one run (in a worker process or a Ray task); never raises: a failure comes back as
    its traceback. A worker whose code is not the sweep's fails its runs (SweepError).
    ``attach``: :func:`~brain.aibo.experiments.run_experiment`'s hook (runs in this process)."""
    try:
        here = code_revision()
        if here != task.sweep["code"]:
            raise SweepError(f"this worker ({os.uname().nodename}) runs code {here}, the sweep "
                             f"{task.sweep['code']}: install the same revision on every node")
        config = with_overrides(AiboConfig(), task.overrides)
        with tempfile.TemporaryDirectory(prefix="aibo-run-") as scratch:
            options = None
            if task.options is not None:
                options = Path(scratch) / OPTIONS
                options.write_bytes(task.options)
            out = Path(task.workdir) if task.workdir else Path(scratch) / "run"
            results = run_experiment(task.experiment, out, seed=task.seed, minutes=task.minutes,
                                     light=task.light, robot=task.robot, options_from=options,
                                     config=config, progress=progress,
                                     options_label=task.options_label, attach=attach)
            results["sweep"] = task.sweep
            write_json(out / RESULTS, results)
            files = (None if task.workdir else
                     {p.name: p.read_bytes() for p in sorted(out.iterdir()) if p.is_file()})
        return Outcome(task.name, results, files=files)
    except Exception:
        return Outcome(task.name, None, error=traceback.format_exc())


class Executor(Protocol):
    """Where runs go. ``slots``: how many run at once; ``local``: it writes into the sweep's
    directory itself (else it sends the files back)."""

    slots: int
    local: bool

    def submit(self, task: Task) -> None:
        """Start the task (never more than ``slots`` are in flight)."""

    def poll(self, timeout: float) -> list[Outcome]:
        """The tasks finished within ``timeout`` s (at least one if any is in flight and ends)."""

    def close(self) -> None:
        """Stop: drop what is in flight, free the workers (and a cluster started for this)."""


def _die_with(parent: int) -> None:
    """A pool worker's initializer: a worker whose sweep is killed (SIGKILL too) is killed with
    it, not left making a run nobody collects (Linux's PR_SET_PDEATHSIG; elsewhere a no-op)."""
    with contextlib.suppress(OSError, AttributeError):
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGKILL)  # 1: PR_SET_PDEATHSIG
    if os.getppid() != parent:  # the sweep died before the line above
        os._exit(1)


class LocalPool:
    """The runs on this machine: in this process with one job (``progress(task)`` gives each
    run's progress callback, ``attach(task)`` its run_experiment hook, e.g. the live view),
    else in a pool of ``jobs`` processes. Raises :class:`ExperimentError` if ``jobs`` < 1 or
    ``attach`` is given with more than one job."""

    local = True

    def __init__(self, jobs: int = 1,
                 progress: Callable[[Task], Callable[[float, RunRecord], None]] | None = None,
                 attach: Callable[[Task], Attach | None] | None = None) -> None:
        if jobs < 1:
            raise ExperimentError(f"jobs must be >= 1, got {jobs}")
        if attach is not None and jobs != 1:
            raise ExperimentError("the live view and the run's recording need --jobs 1")
        self.slots = jobs
        self._progress = progress
        self._attach = attach
        self._queue: list[Task] = []
        self._pool: ProcessPoolExecutor | None = None
        self._futures: dict[Future[Outcome], str] = {}

    def submit(self, task: Task) -> None:
        if self.slots == 1:
            self._queue.append(task)
            return
        if self._pool is None:
            self._pool = ProcessPoolExecutor(max_workers=self.slots, initializer=_die_with,
                                             initargs=(os.getpid(),))
        self._futures[self._pool.submit(execute, task)] = task.name

    def poll(self, timeout: float) -> list[Outcome]:
        if self._queue:
            task = self._queue.pop(0)
            return [execute(task, self._progress(task) if self._progress else None,
                            self._attach(task) if self._attach else None)]
        if not self._futures:
            return []
        finished, _ = wait_futures(self._futures, timeout=timeout, return_when=FIRST_COMPLETED)
        outcomes = []
        for future in finished:
            name = self._futures.pop(future)
            try:
                outcomes.append(future.result())
            except BrokenProcessPool as err:  # a worker died (killed, out of memory)
                outcomes.append(Outcome(name, None, error=f"the worker process died: {err}"))
        if any(o.error and o.error.startswith("the worker process died") for o in outcomes):
            self._pool = None  # a broken pool takes no more work: the next submit makes another
        return outcomes

    def close(self) -> None:
        if self._pool is None:
            return
        if self._futures:  # interrupted: the runs in flight are lost anyway, stop them now
            for process in list((getattr(self._pool, "_processes", None) or {}).values()):
                process.terminate()
        self._pool.shutdown(wait=not self._futures, cancel_futures=True)
        self._pool, self._futures = None, {}


class RayCluster:
    """The runs as Ray tasks (one CPU each) on the cluster at ``address`` (``ray://HOST:PORT``
    through Ray Client, or a GCS ``HOST:PORT`` this machine belongs to), or with ``"auto"`` the
    one ``RAY_ADDRESS`` names, else a local Ray started for the sweep (``cpus`` CPUs, loopback
    only, its files in a temporary directory) and stopped after it. If Ray is initialised
    already (the Python API), that cluster is used and left running.

    Raises :class:`~protocols.extras.MissingExtra` if Ray (the ``[cluster]`` extra) is not
    installed, :class:`SweepError` if the cluster cannot be reached.
    """

    local = False

    def __init__(self, address: str = "auto", cpus: int | None = None) -> None:
        try:
            import ray
        except ImportError as err:
            raise MissingExtra("cluster", "ray", "--cluster") from err
        self._ray = ray
        self._temp: str | None = None
        self._owned = not ray.is_initialized()
        if self._owned:
            target = os.environ.get("RAY_ADDRESS") if address == "auto" else address
            try:
                if target:
                    ray.init(address=target, log_to_driver=False, logging_level=logging.WARNING)
                else:
                    self._temp = tempfile.mkdtemp(prefix="aibo-ray-", dir="/tmp")  # short: sockets
                    ray.init(address="local", num_cpus=cpus, include_dashboard=False,
                             _temp_dir=self._temp, _node_ip_address="127.0.0.1",
                             log_to_driver=False, logging_level=logging.WARNING)
            except (ConnectionError, RuntimeError, ValueError) as err:
                self._cleanup()
                raise SweepError(f"cannot reach the Ray cluster {target or '(local)'}: {err}") \
                    from err
        self._remote = ray.remote(num_cpus=1)(execute)
        self.slots = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._refs: dict[Any, str] = {}

    def submit(self, task: Task) -> None:
        self._refs[self._remote.remote(task)] = task.name

    def poll(self, timeout: float) -> list[Outcome]:
        if not self._refs:
            return []
        ready, _ = self._ray.wait(list(self._refs), num_returns=1, timeout=timeout)
        outcomes = []
        for ref in ready:
            name = self._refs.pop(ref)
            try:
                outcomes.append(self._ray.get(ref))
            except self._ray.exceptions.RayError as err:  # the worker or its node died
                outcomes.append(Outcome(name, None, error=f"the Ray task failed: {err}"))
        return outcomes

    def close(self) -> None:
        for ref in self._refs:
            with contextlib.suppress(Exception):
                self._ray.cancel(ref, force=True)
        self._refs.clear()
        if self._owned:
            self._ray.shutdown()
        self._cleanup()

    def _cleanup(self) -> None:
        if self._temp is not None:
            shutil.rmtree(self._temp, ignore_errors=True)
            self._temp = None


def executor_for(cluster: str | None, jobs: int = 1, progress: Callable[
        [Task], Callable[[float, RunRecord], None]] | None = None,
        attach: Callable[[Task], Attach | None] | None = None) -> Executor:
    """``--cluster`` and ``--jobs`` as an executor: a :class:`LocalPool` of ``jobs`` without a
    cluster, else a :class:`RayCluster` (``"auto"`` or an address; a local Ray gets ``jobs``
    CPUs when ``jobs`` > 1, else all of them). ``attach`` (local, one job only): each run's
    hook. Raises :class:`ExperimentError` for ``attach`` with a cluster or several jobs."""
    if cluster is None:
        return LocalPool(jobs, progress, attach)
    if attach is not None:
        raise ExperimentError("the live view and the run's recording run without --cluster")
    return RayCluster(cluster, cpus=jobs if jobs > 1 else None)


# ----------------------------------------------------------------------------- the runner


@dataclass
class SweepResult:
    """What a sweep did: the summaries written (``{directory: summary}``), every run's results
    (``{name: results}``), the runs that failed (``{name: reason}``) and how many were skipped
    (there already) or made by copying an identical one."""

    summaries: dict[str, dict[str, Any]]
    results: dict[str, dict[str, Any]]
    failed: dict[str, str]
    skipped: int = 0
    copied: int = 0


class Display(Protocol):
    """The sweep's progress, told by :func:`run_sweep` (``brain.aibo.cli`` draws it)."""

    def update(self, done: int, running: int, failed: int, total: int,
               robot_seconds: float, remaining_robot_seconds: float) -> None: ...

    def finished(self, run: Run, results: dict[str, Any]) -> None: ...

    def failed(self, run: Run, reason: str) -> None: ...


@contextlib.contextmanager
def _locked(root: Path) -> Iterator[None]:
    root.mkdir(parents=True, exist_ok=True)
    with open(root / LOCK, "w") as fh:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise SweepError(f"another sweep is writing into {root}") from None
        yield


def _read_results(path: Path) -> dict[str, Any] | None:
    try:
        with open(path, encoding="utf-8") as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


def _check_spec(root: Path, spec: dict[str, Any]) -> None:
    """Refuses (SweepError) a root whose sweep.json is another sweep's."""
    there = _read_results(root / SWEEP_FILE)
    if there is None:
        if (root / SWEEP_FILE).exists():
            raise SweepError(f"{root / SWEEP_FILE} cannot be read; use another --out")
        return
    differ = sorted(k for k in (set(spec) | set(there)) - {"seeds"}
                    if spec.get(k) != there.get(k))
    if differ:
        theirs = ", ".join(f"{k}: {there.get(k)!r}" for k in differ)
        ours = ", ".join(f"{k}: {spec.get(k)!r}" for k in differ)
        raise SweepError(f"{root} holds another sweep ({theirs}; this one has {ours}): use "
                         "another --out, or remove it to start again")


def _temp_dir(final: Path) -> Path:
    return final.parent / f".{final.name}.tmp-{uuid.uuid4().hex[:8]}"


def _clear_temps(final: Path) -> None:
    """A killed sweep's half-made runs: nothing in them counts."""
    for stale in final.parent.glob(f".{final.name}.tmp-*"):
        shutil.rmtree(stale, ignore_errors=True)


def run_sweep(sweep: Sweep, executor: Executor | None = None,
              display: Display | None = None) -> SweepResult:
    """Make the sweep's runs that are not there yet, each after the runs it needs, and write
    the summaries (``summary.json`` per experiment and setting directory).

    A failed run is reported (``display.failed`` with its traceback, and the log) and the sweep
    goes on; the runs that need it fail too. Raises :class:`SweepError` before any run if the
    root holds another sweep, a run's directory holds another configuration's results, or
    another sweep is writing into the root. KeyboardInterrupt stops the runs in flight (they
    are made again next time) and is raised.
    """
    executor = executor or LocalPool()
    root = sweep.root
    code = code_revision()
    by_name = {r.name: r for r in sweep.runs}
    keys: dict[str, str] = {}
    configs: dict[str, dict[str, Any]] = {}
    for run in sweep.runs:
        configs[run.name] = _run_config(run, keys)
        keys[run.name] = _hash({"config": configs[run.name], "code": code})
    spec = {**sweep.spec, "code": code}
    with _locked(root):
        _check_spec(root, spec)
        results: dict[str, dict[str, Any]] = {}
        wrong = []
        for run in sweep.runs:
            if run.experiment == "lighting":
                continue  # combined again from its runs' results (cheap)
            there = root / run.name
            _clear_temps(there)
            if there.exists():
                res = _read_results(there / RESULTS)
                if res is not None and res.get("sweep", {}).get("key") == keys[run.name]:
                    results[run.name] = res
                else:
                    wrong.append(run.name)
        if wrong:
            raise SweepError(f"{root} holds runs of another configuration or code revision ("
                             f"{', '.join(wrong[:3])}{'...' if len(wrong) > 3 else ''}): use "
                             "another --out, or remove them to start again")
        write_json(root / SWEEP_FILE, {**spec, "seeds": sorted(
            {r.seed for r in sweep.runs} | set((_read_results(root / SWEEP_FILE) or {}).get(
                "seeds", [])))})
        state = _State(sweep, executor, display, keys, configs, results, code)
        skipped = len(results)
        try:
            state.loop()
        finally:
            executor.close()
        summaries = {}
        for group, (experiment, setting, names) in sweep.groups.items():
            made = [n for n in names if n in state.results]
            summary = summarise(experiment, [state.results[n] for n in made])
            summary["seeds"] = [by_name[n].seed for n in made]
            summary["setting"] = dict(setting)
            summary["failed"] = {str(by_name[n].seed): state.failed[n]
                                 for n in names if n in state.failed}
            write_json(root / group / SUMMARY if group else root / SUMMARY, summary)
            summaries[group] = summary
    return SweepResult(summaries, state.results, state.failed, skipped, state.copied)


class _State:
    """The scheduling of one run_sweep: dependencies, copies of identical runs, the executor."""

    def __init__(self, sweep: Sweep, executor: Executor, display: Display | None,
                 keys: dict[str, str], configs: dict[str, dict[str, Any]],
                 results: dict[str, dict[str, Any]], code: str) -> None:
        self.sweep, self.executor, self.display = sweep, executor, display
        self.keys, self.configs, self.code = keys, configs, code
        self.results = results
        self.failed: dict[str, str] = {}
        self.running: dict[str, Path] = {}  # name -> its temporary directory
        self.copied = 0
        self.robot_seconds = 0.0
        self.waiting = [r for r in sweep.runs if r.name not in results]
        self.by_name = {r.name: r for r in sweep.runs}
        self.runs = [r for r in sweep.runs if r.experiment != "lighting"]  # the combined: not
        first: dict[str, str] = {}
        for run in self.runs:
            first.setdefault(keys[run.name], run.name)
        # On the default emulator one configuration gives one run: make it once, copy it.
        self.twin = {r.name: first[keys[r.name]] for r in self.runs
                     if r.robot is None and first[keys[r.name]] != r.name}

    def loop(self) -> None:
        while self.waiting or self.running:
            self._start_ready()
            self._show()
            if not self.running:
                # Every run waits on a run first in the plan, so something could start.
                assert not self.waiting, f"runs wait on nothing running: {self.waiting}"
                break
            for outcome in self.executor.poll(timeout=0.5):
                self._finish(outcome)
            self._show()

    def _start_ready(self) -> None:
        progressed = True
        while progressed:
            progressed = False
            for run in list(self.waiting):
                needs = list(run.needs)
                twin = self.twin.get(run.name)
                if twin is not None:
                    needs.append(twin)
                bad = [n for n in needs if n in self.failed]
                if bad:
                    self.waiting.remove(run)
                    self._fail(run, f"it needs {bad[0]}, which failed")
                    progressed = True
                    continue
                if not all(n in self.results for n in needs):
                    continue
                if run.experiment == "lighting":
                    self.waiting.remove(run)
                    self._combine(run)
                    progressed = True
                elif twin is not None:
                    self.waiting.remove(run)
                    self._copy(run, twin)
                    progressed = True
                elif len(self.running) < self.executor.slots:
                    self.waiting.remove(run)
                    self._submit(run)

    def _submit(self, run: Run) -> None:
        final = self.sweep.root / run.name
        temp = _temp_dir(final)
        options = label = None
        if run.options is not None:
            source = (self.sweep.root / run.options / OPTIONS if run.options in self.keys
                      else Path(run.options))
            options, label = source.read_bytes(), (run.options if run.options in self.keys
                                                   else str(source))
        meta = {"key": self.keys[run.name], "config": self.configs[run.name], "code": self.code,
                "setting": dict(run.overrides)}
        if self.executor.local:
            temp.mkdir(parents=True)
        self.running[run.name] = temp
        self.executor.submit(Task(run.name, run.experiment, run.seed, run.minutes, run.light,
                                  run.robot, run.overrides, options, label, meta,
                                  str(temp) if self.executor.local else None))

    def _finish(self, outcome: Outcome) -> None:
        run = self.by_name[outcome.name]
        temp = self.running.pop(run.name)
        if outcome.results is None:
            shutil.rmtree(temp, ignore_errors=True)
            self._fail(run, outcome.error or "no results")
            return
        if outcome.files is not None:
            temp.mkdir(parents=True)
            for name, data in outcome.files.items():
                (temp / name).write_bytes(data)
        self._commit(run, temp, outcome.results)
        self.robot_seconds += float(outcome.results.get("robot_seconds") or 0.0)

    def _commit(self, run: Run, temp: Path, results: dict[str, Any]) -> None:
        """The run is there: its directory gets its name (one rename)."""
        final = self.sweep.root / run.name
        temp.chmod(0o755)
        os.rename(temp, final)
        self.results[run.name] = results
        if self.display:
            self.display.finished(run, results)

    def _copy(self, run: Run, twin: str) -> None:
        final = self.sweep.root / run.name
        temp = _temp_dir(final)
        shutil.copytree(self.sweep.root / twin, temp)
        log.info("%s: a copy of %s (the same configuration)", run.name, twin)
        self.copied += 1
        self._commit(run, temp, self.results[twin])

    def _combine(self, run: Run) -> None:
        bright, dim = run.needs
        result = lighting_result(run.seed, run.minutes, {"bright": self.results[bright],
                                                         "dim": self.results[dim]})
        result["sweep"] = {"setting": dict(run.overrides)}
        write_json(self.sweep.root / run.name / RESULTS, result)
        self.results[run.name] = result

    def _fail(self, run: Run, reason: str) -> None:
        self.failed[run.name] = reason
        log.error("run %s (experiment %s, seed %d) failed: %s", run.name, run.experiment,
                  run.seed, reason)
        if self.display:
            self.display.failed(run, reason)

    def _show(self) -> None:
        if not self.display:
            return
        done = sum(r.name in self.results for r in self.runs)
        failed = sum(r.name in self.failed for r in self.runs)
        left = sum(r.minutes * 60.0 for r in self.runs if r.name not in self.results
                   and r.name not in self.failed and r.name not in self.twin)
        self.display.update(done, len(self.running), failed, len(self.runs), self.robot_seconds,
                            left)


def run_seeds(
    experiment: str,
    out: str | os.PathLike[str],
    seeds: Sequence[int],
    *,
    minutes: float = 30.0,
    light: str = "bright",
    robot: str | None = None,
    options_from: str | os.PathLike[str] | None = None,
    jobs: int = 1,
    cluster: str | None = None,
    settings: Sequence[Overrides] = ((),),
) -> SweepResult:
    """One experiment (or "all") over ``seeds`` into ``out`` (the layout of :func:`plan`), on
    ``jobs`` local processes or the Ray ``cluster``; returns what :func:`run_sweep` returns and
    raises what :func:`plan`, :func:`executor_for` and :func:`run_sweep` raise."""
    sweep = plan(experiment, out, seeds, minutes=minutes, light=light, robot=robot,
                 options_from=options_from, settings=settings)
    return run_sweep(sweep, executor_for(cluster, jobs))

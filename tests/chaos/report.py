"""``make chaos``: run the fault suite (``tests/chaos/``, and the existing tests that already
cover a fault, listed in :data:`FAULTS`) and write ``docs/FAULTS.md`` from what it measured.

    python -m tests.chaos.report [--json PATH] [--out docs/FAULTS.md] [--from-json PATH]

The table is written even when a test fails (its row says so), and the exit status is pytest's.
``--from-json`` only rewrites the page from an earlier run's figures.
"""

from __future__ import annotations

import argparse
import datetime
import json
import logging
import os
import platform
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
log = logging.getLogger("tests.chaos.report")


@dataclass(frozen=True)
class Fault:
    """One row: the fault, what must hold, and the tests that hold it (node ids; the chaos
    suite's own first, then the existing tests reused as they are)."""

    fault: str
    holds: str
    tests: tuple[str, ...]


C = "tests/chaos/"
FAULTS = (
    Fault(
        "Emulator SIGKILLed under a walking driver, restarted on its port",
        "typed retryable error, reconnect by itself, the robot still until commanded",
        (
            C + "test_killed.py::"
            "test_a_killed_emulator_is_a_typed_error_a_reconnect_and_a_robot_standing_still",
            "tests/driver/test_faults.py::test_server_killed_and_restarted_mid_stream",
            "aibo_driver/conformance/test_reconnect.py::test_reconnect_after_the_server_restarts",
        ),
    ),
    Fault(
        "Emulator frozen (SIGSTOP) under a walking driver",
        "walk() raises LinkStale within 0.5 s; recovers on SIGCONT without walking",
        (
            "tests/driver/test_stale.py::"
            "test_a_frozen_robot_makes_walk_raise_within_half_a_second_and_recovers",
            "tests/driver/test_stale.py::"
            "test_a_robot_frozen_past_the_ping_timeout_is_lost_and_reconnected_standing",
        ),
    ),
    Fault(
        "Driver frozen (SIGSTOP) while walking",
        "the walk stops by the walk command's expiry within 0.5 s",
        (C + "test_frozen.py::test_a_frozen_driver_stops_walking_by_the_walk_commands_expiry",),
    ),
    Fault(
        "Link cut mid-walk, the kernel keeping the client's jobs (orphans=keep)",
        "the driver's own expiry stops the walk",
        (
            "aibo_driver/conformance/test_orphans.py::"
            "test_the_drivers_expiry_stops_a_walk_after_the_link_is_cut",
        ),
    ),
    Fault(
        "Link commander frozen (SIGSTOP) while walking, with a 5 s command expiry",
        "the lease is dropped after the lease timeout and the walk stopped",
        (
            C + "test_frozen.py::test_a_frozen_link_commander_loses_its_lease_and_the_robot_stops",
            "tests/link/test_serve.py::test_a_quiet_commander_loses_the_lease_and_its_walk_stops",
        ),
    ),
    Fault(
        "Wrong and missing CURVE keys",
        "refused with a clear LinkRefused; nothing reaches the robot",
        (
            C + "test_keys.py::test_wrong_and_missing_curve_keys_are_refused_and_reach_nothing",
            "tests/link/test_serve.py::test_curve_lets_in_allowed_keys_only",
        ),
    ),
    Fault(
        "6000-job flood from one URBI connection",
        "another client keeps >= 29 fps camera, round trip < 2 ms; errors past the cap",
        (
            C + "test_floods.py::"
            "test_a_6000_job_flood_leaves_another_client_its_camera_and_round_trip",
            "tests/emulator/test_fairness.py::"
            "test_a_flood_from_one_connection_leaves_another_its_camera_and_round_trip",
        ),
    ),
    Fault(
        "Link floods: 50,000 bad-version frames, 20,000 distinct HELLOs",
        "bounded log and client table; the commander keeps its lease and round trip",
        (
            C + "test_floods.py::"
            "test_link_floods_leave_a_walking_commander_served_and_the_server_bounded",
            "tests/link/test_bounded.py::test_a_flood_of_frames_of_another_version_gives_a_bounded_log",
            "tests/link/test_bounded.py::test_many_distinct_hellos_leave_the_client_table_bounded",
        ),
    ),
    Fault(
        "Served robot's URBI link wedged (its sends block)",
        "other Link clients' pings, heartbeats and e-stop still answered",
        (
            "tests/link/test_stuck_robot.py::"
            "test_a_wedged_robot_link_delays_neither_heartbeats_nor_the_estop",
        ),
    ),
    Fault(
        "Damaged replies and a link cut inside a message",
        "counted, logged, resynchronised or reconnected; never a crash",
        (
            "tests/driver/test_faults.py::"
            "test_damaged_replies_are_counted_logged_and_resynchronised",
            "tests/driver/test_faults.py::test_a_link_cut_inside_a_message_is_a_reconnect_not_a_crash",
        ),
    ),
    Fault(
        "Segmented recorder SIGKILLed",
        "closed segments open in a seeking reader; the torn one replays and recovers",
        (
            "tests/recording/test_segments.py::"
            "test_a_killed_segmented_recorder_loses_at_most_its_open_segment",
        ),
    ),
)


def node_ids() -> list[str]:
    return [test for fault in FAULTS for test in fault.tests]


def run(json_path: Path) -> int:
    """Run the fault suite with the figures plugin; pytest's exit status."""
    extra = [t for t in node_ids() if not t.startswith(C)]
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider"]
    cmd += ["-p", "tests.chaos.record", "--faults-json", str(json_path), C, *extra]
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(filter(None, [str(ROOT), os.environ.get("PYTHONPATH")])),
    }
    return subprocess.run(cmd, cwd=ROOT, env=env, check=False).returncode


def _value(value: object) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _figure(name: str, value: object) -> str:
    """``"walk stopped after (s)", 0.25`` -> ``walk stopped after 0.25 s``."""
    if name.endswith(")") and " (" in name:
        label, unit = name[:-1].rsplit(" (", 1)
        if unit in ("s", "ms", "deg", "fps"):
            return f"{label} {_value(value)} {unit}"
        return f"{label} ({unit}): {_value(value)}"
    return f"{name}: {_value(value)}"


def _cell(text: str) -> str:
    return text.replace("|", "\\|")


def render(results: dict, commit: str) -> str:
    tests = results["tests"]
    started = datetime.datetime.fromtimestamp(results["started"], datetime.UTC)
    took = results["finished"] - results["started"]
    out = [
        "# Faults: what the stack does when things break",
        "",
        "Made by `make chaos` (`tests/chaos/report.py`): the fault suite in `tests/chaos/` and the",
        "existing tests that already covered a fault, run on loopback, each stopping by itself.",
        "Every number below was measured by that run; do not edit this page by hand. The suite's",
        "slow tests carry the `chaos` marker (`make test` leaves them out); its fast ones, and the",
        "reused tests, run in `make test` too. Wall-clock figures vary with the machine's load.",
        "",
        f"Run: {started:%Y-%m-%d %H:%M} UTC, commit `{commit}`, {results['machine']}, "
        f"{os.cpu_count()} cores, Python {results['python']}, {took:.0f} s.",
        "",
        "| Fault | Must hold | Measured | Tests |",
        "|---|---|---|---|",
    ]
    for fault in FAULTS:
        measured, cited = [], []
        for nodeid in fault.tests:
            entry = tests.get(nodeid)
            path, _, name = nodeid.partition("::")
            if entry is None:
                cited.append(f"`{path}::{name}`: not run")
                continue
            outcome = entry["outcome"]
            if entry.get("reruns"):
                outcome += f" after {entry['reruns']} rerun(s)"
            if entry.get("error") and entry["outcome"] != "passed":
                outcome += f" ({entry['error']})"
            cited.append(f"`{path}::{name}`: {outcome}, {entry['duration']:.1f} s")
            measured += [_figure(k, v) for k, v in entry["figures"].items()]
        if not measured:
            measured = [
                "the reused tests' bounds held"
                if all(tests.get(t, {}).get("outcome") == "passed" for t in fault.tests)
                else "see the tests"
            ]
        out.append(
            "| "
            + " | ".join(
                [
                    _cell(fault.fault),
                    _cell(fault.holds),
                    _cell("; ".join(measured)),
                    "<br>".join(_cell(c) for c in cited),
                ]
            )
            + " |"
        )
    out += [
        "",
        "How to read it: a time is from the fault (the signal sent, the flood begun) to what",
        "the row names, in wall seconds on the PC. 'Legs still' is the first sensor frame after",
        "which the hip joints stay within 0.5 degrees of where they end up, as a second",
        "connection sees them. A frozen Link commander's lease runs from its last heartbeat, up",
        "to one heartbeat interval before the freeze.",
        "",
    ]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None, help="keep the figures here")
    parser.add_argument("--out", type=Path, default=ROOT / "docs" / "FAULTS.md")
    parser.add_argument("--from-json", type=Path, default=None, help="render only, from a run")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    status = 0
    if args.from_json is not None:
        json_path = args.from_json
    else:
        json_path = args.json or Path(tempfile.gettempdir()) / f"aibo-faults-{os.getpid()}.json"
        status = run(json_path)
        if not json_path.exists():
            log.error("the fault suite wrote no figures (pytest exited %d)", status)
            return status or 1
    results = json.loads(json_path.read_text())
    commit = (
        subprocess.run(
            ["git", "describe", "--always", "--dirty"],
            cwd=ROOT,
            capture_output=True,
            text=True,
            check=False,
        ).stdout.strip()
        or "unknown"
    )
    args.out.write_text(render(results, commit))
    log.info("wrote %s from %s (%s)", args.out, json_path, platform.node() or "this machine")
    if args.json is None and args.from_json is None:
        json_path.unlink()
    return status


if __name__ == "__main__":
    sys.exit(main())

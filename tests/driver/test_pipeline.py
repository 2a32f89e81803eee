"""Pipelined lockstep (``?pipeline=1``) and the child-process emulator (``?process=1``).

The emulator runs one advance ahead of the brain. What a user must be able to rely on: the data
handed out is never newer than ``robot.time()``, a command takes effect exactly one cycle later
than without the pipeline, a seed gives the same run however long the brain thinks between
advances, and closing the robot ends the child process.
"""

import os
import random
import socket
import subprocess
import sys
import textwrap
import time

import pytest

import aibo_driver
from aibo_driver.errors import BadUrl
from aibo_driver.url import parse_url
from protocols import ers7

CYCLE = ers7.TIMING.cycle
SEED = 4
IN_PROCESS = f"emulator://?lockstep=1&seed={SEED}&pipeline=1&process=0"
CHILD = f"emulator://?lockstep=1&seed={SEED}&pipeline=1"

pytestmark = pytest.mark.timeout(120)


# ----------------------------------------------------------------------------- URLs


def test_pipeline_urls():
    url = parse_url("emulator://?lockstep=1&pipeline=1")
    assert url.pipeline and url.process  # the pipeline pays off only with a second process
    url = parse_url("emulator://?lockstep=1&pipeline=1&process=0")
    assert url.pipeline and not url.process
    url = parse_url("emulator://?lockstep=1&process=1")
    assert url.process and not url.pipeline
    assert "process" not in url.emulator  # not an Emulator() argument
    url = parse_url("urbi://127.0.0.1:54001?lockstep=1&pipeline=1")
    assert url.pipeline and url.lockstep
    assert not parse_url("emulator://?lockstep=1").pipeline


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("emulator://?pipeline=1", "needs lockstep=1"),
        ("urbi://h?pipeline=1", "needs lockstep=1"),
        ("emulator://?lockstep=1&pipeline=2", "not 0 or 1"),
        ("urbi://h?lockstep=1&process=1", "unknown option"),  # a real robot is not our child
    ],
)
def test_bad_pipeline_urls(text, words):
    with pytest.raises(BadUrl, match=words):
        parse_url(text)


# ----------------------------------------------------------------------------- semantics


def _head_run(url: str, steps: int = 14, think=None) -> list[tuple[float, float, int]]:
    """Command headPan at step 3 and walk from step 6; (time, headPan, camera seq) per step."""
    out = []
    with aibo_driver.connect(url) as robot:
        robot.motors_on()
        for step in range(steps):
            if step == 3:
                robot.head(pan=0.8, duration=None)
            if step == 6:
                robot.walk(0.1, 0.3)
            if think is not None:
                think()
            now = robot.advance(CYCLE)
            frame = robot.sensors()
            out.append((now, round(frame.joints["headPan"], 6), robot.camera().seq))
    return out


def test_commands_take_effect_exactly_one_cycle_later():
    base = _head_run(f"emulator://?lockstep=1&seed={SEED}")
    piped = _head_run(IN_PROCESS)
    assert [t for t, _, _ in piped] == [t for t, _, _ in base]  # same robot times handed out
    pans_base = [p for _, p, _ in base]
    pans_piped = [p for _, p, _ in piped]
    assert pans_base[3] != pans_base[2]  # the head moved in the cycle after the command...
    assert pans_piped[3] == pans_piped[2] and pans_piped[4] != pans_piped[3]  # ...or one later
    assert pans_piped[1:] == pans_base[:-1]  # the same motion, one cycle late


def test_data_handed_out_is_never_newer_than_robot_time():
    with aibo_driver.connect(IN_PROCESS) as robot:
        for _ in range(5):
            now = robot.advance(CYCLE)
            time.sleep(0.05)  # the emulator has long finished the next cycle by now
            assert robot.time() == now
            assert robot.sensors().robot_time == pytest.approx(now)
            assert robot.camera().robot_time == pytest.approx(now)
            chunks = list(robot.audio(timeout=0))
            assert chunks and max(c.robot_time for c in chunks) == pytest.approx(now)


def test_a_seed_gives_the_same_run_however_long_the_brain_thinks():
    rng = random.Random(1)
    steady = _head_run(IN_PROCESS)
    jittery = _head_run(IN_PROCESS, think=lambda: time.sleep(rng.choice((0.0, 0.0, 0.004, 0.02))))
    assert jittery == steady


def test_longer_advances_run_the_difference():
    with aibo_driver.connect(IN_PROCESS) as robot:
        start = robot.time()
        assert robot.advance(CYCLE) == pytest.approx(start + CYCLE)
        assert robot.advance(3 * CYCLE) == pytest.approx(start + 4 * CYCLE)
        assert robot.sensors().robot_time == pytest.approx(start + 4 * CYCLE)
        assert robot.advance(CYCLE) == pytest.approx(start + 7 * CYCLE)  # 3 cycles ran ahead


# ----------------------------------------------------------------------------- child process


def test_child_process_emulator_runs_the_same_world_and_ends_on_close():
    robot = aibo_driver.connect(CHILD)
    try:
        child = robot._backend.process.popen  # the backend's handle; tests only
        assert child.poll() is None and robot.emulator is None
        child_run = []
        for _ in range(4):
            robot.advance(CYCLE)
            child_run.append(robot.sensors().joints)
    finally:
        robot.close()
    assert child.poll() is not None  # reaped: no orphan
    with aibo_driver.connect(IN_PROCESS) as robot:
        thread_run = []
        for _ in range(4):
            robot.advance(CYCLE)
            thread_run.append(robot.sensors().joints)
    assert child_run == thread_run


def test_the_child_ends_when_its_parent_dies():
    # A parent that starts the child emulator and dies without closing anything.
    code = textwrap.dedent(
        """
        import os
        from aibo_driver.urbi.embedded import EmulatorProcess
        from emulator.options import EmulatorOptions
        child = EmulatorProcess(EmulatorOptions(lockstep=True, seed=1))
        print(child.pid, flush=True)
        os._exit(0)
        """
    )
    parent = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, check=True
    )
    pid = int(parent.stdout.split()[0])
    deadline = time.monotonic() + 30
    while _alive(pid) and time.monotonic() < deadline:
        time.sleep(0.05)
    alive = _alive(pid)
    if alive:
        os.kill(pid, 9)
    assert not alive, "the emulator child outlived its parent"


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie, adopted by init but not yet reaped, counts as ended)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_a_cycles_motion_commands_go_out_with_its_next_advance(monkeypatch):
    """Pipelined, walk and joint commands wait for the next send (an advance, or any command
    that is not a motion), so a cycle costs one send; the bytes and their order are the same."""
    sent: list[tuple[socket.socket, bytes]] = []
    sendall = socket.socket.sendall

    def spy(sock, data, *args):
        sent.append((sock, bytes(data)))
        return sendall(sock, data, *args)

    monkeypatch.setattr(socket.socket, "sendall", spy)
    with aibo_driver.connect(IN_PROCESS) as robot:
        robot.motors_on()
        robot.advance(CYCLE)
        sock = robot._conn._sock
        start = len(sent)

        def ours() -> list[bytes]:
            return [data for s, data in sent[start:] if s is sock]

        robot.walk(0.1, 0.3)
        robot.head(pan=0.5)
        assert ours() == []
        robot.advance(CYCLE)
        [batch] = ours()
        assert batch.index(b"robot.walk(") < batch.index(b"headPan.val") < batch.index(
            b"emulator.advance(")
        robot.stop()
        robot.estop()  # not a motion command: out at once, behind the deferred stop
        stops = b"robot.stopwalk();\nrobot.stopturn();\n"
        assert ours()[1:] == [stops + robot._conn.session.estop_commands()]
    with aibo_driver.connect(f"emulator://?lockstep=1&seed={SEED}") as robot:  # unpipelined
        robot.motors_on()
        robot.advance(CYCLE)
        start, sock = len(sent), robot._conn._sock
        robot.walk(0.1, 0.3)
        assert any(b"robot.walk(" in data for s, data in sent[start:] if s is sock)

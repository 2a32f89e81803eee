"""``aibo serve`` and ``aibo keys``, through their argparse front ends."""

from __future__ import annotations

import argparse
import signal
import socket

import zmq.auth

import aibo_driver
from aibo_driver.link import cli as link_cli
from tests.link.serving import aibo_serve

_ANY_PORT = "tcp://127.0.0.1:0"


def run(command: str, *argv: str) -> int:
    """``aibo COMMAND ARGV...`` as aibo_cli wires it: add_<command>_parser, run_<command>."""
    parser = argparse.ArgumentParser()
    getattr(link_cli, f"add_{command}_parser")(parser.add_subparsers())
    return getattr(link_cli, f"run_{command}")(parser.parse_args([command, *argv]))


def test_keys_makes_owner_only_certificates_that_zmq_reads(tmp_path, capsys):
    keys = tmp_path / "keys"
    assert run("keys", str(keys)) == 0
    assert run("keys", str(keys), "--client", "recorder") == 0
    names = sorted(p.relative_to(keys).as_posix() for p in keys.rglob("*") if p.is_file())
    assert names == [
        "allowed/client.key",
        "allowed/recorder.key",
        "client.key",
        "client.key_secret",
        "recorder.key",
        "recorder.key_secret",
        "server.key",
        "server.key_secret",
    ]
    for path in keys.rglob("*"):
        assert path.stat().st_mode & 0o777 == (0o700 if path.is_dir() else 0o600), path
    public, secret = zmq.auth.load_certificate(keys / "recorder.key_secret")
    assert secret is not None and len(public) == len(secret) == 40
    assert zmq.auth.load_certificate(keys / "allowed" / "recorder.key") == (public, None)
    assert "keys=" in capsys.readouterr().out
    assert run("keys", str(keys)) == 1  # never overwrites silently
    assert "--force" in capsys.readouterr().err


def test_serve_refuses_a_lan_address_without_keys(capsys):
    assert run("serve", "emulator://", "--bind", "tcp://0.0.0.0:5555") == 2
    assert "CURVE" in capsys.readouterr().err


def test_serve_and_keys_say_what_to_check_for_bad_input(tmp_path, capsys):
    assert run("serve", "emulator://", "--bind", "127.0.0.1:5555") == 2
    assert "tcp://HOST:PORT" in capsys.readouterr().err
    assert run("serve", "emulator://", "--keys", str(tmp_path / "none")) == 2
    assert "make them with `aibo keys" in capsys.readouterr().err
    assert run("keys", str(tmp_path / "keys"), "--client", "server") == 1
    assert "choose another client name" in capsys.readouterr().err
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert run("serve", "emulator://?lockstep=1", "--bind", f"tcp://127.0.0.1:{port}") == 2
    err = capsys.readouterr().err
    assert err.startswith("aibo serve: cannot listen on 127.0.0.1") and "PORT+1" in err
    assert run("serve", "emulator://?lockstep=1", "--bind", _ANY_PORT, "--max-clients", "0") == 2
    assert "max_clients must be at least 1" in capsys.readouterr().err


def test_serve_runs_until_sigterm():
    with aibo_serve("emulator://?lockstep=1") as (proc, url):
        with aibo_driver.connect(url) as robot:
            robot.motors_on()
            assert robot.advance(0.064) > 0 and robot.sensors() is not None
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=10) == 0

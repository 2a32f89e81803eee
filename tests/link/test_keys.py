"""Where ``aibo serve`` may listen and its CURVE keys: bad input gives a typed error that says
what to check."""

from __future__ import annotations

import socket

import pytest

from aibo_driver import BadArgument
from aibo_driver.link.cli import make_keys
from aibo_driver.link.keys import ServerKeys, check_bind, is_loopback
from aibo_driver.link.server import LinkServer


def test_loopback_binds_are_taken_as_they_are():
    assert check_bind("tcp://127.0.0.1:5555", None) == ("127.0.0.1", 5555)
    assert check_bind("tcp://localhost", None) == ("localhost", 0)
    assert check_bind("tcp://[::1]:6000", None) == ("::1", 6000)
    assert is_loopback("127.0.0.2") and not is_loopback("192.168.1.5")
    assert not is_loopback("aibo.local")  # a name may resolve to anything


@pytest.mark.parametrize(
    ("bind", "says"),
    [
        ("127.0.0.1:5555", "tcp://HOST:PORT"),
        ("udp://127.0.0.1:5555", "tcp://HOST:PORT"),
        ("tcp://:5555", "tcp://HOST:PORT"),
        ("tcp://127.0.0.1:port", "0..65535"),
        ("tcp://127.0.0.1:70000", "0..65535"),
        ("tcp://0.0.0.0:5555", "aibo keys DIR"),
        ("tcp://192.168.1.5:5555", "bind 127.0.0.1"),
    ],
)
def test_a_bad_or_open_bind_address_is_a_bad_argument(bind, says):
    with pytest.raises(BadArgument, match=says) as err:
        check_bind(bind, None)
    assert isinstance(err.value, ValueError)  # what callers caught before


def test_a_lan_address_is_accepted_with_keys(tmp_path):
    make_keys(tmp_path / "keys")
    keys = ServerKeys.load(tmp_path / "keys")
    assert check_bind("tcp://0.0.0.0:5555", keys) == ("0.0.0.0", 5555)


def test_bad_key_files_are_bad_arguments_that_say_how_to_make_keys(tmp_path):
    with pytest.raises(BadArgument, match="aibo keys"):
        ServerKeys.load(tmp_path / "none")  # no keys directory at all
    keys = tmp_path / "keys"
    make_keys(keys)
    secret = keys / "server.key_secret"
    secret.write_text("not a certificate\n")
    with pytest.raises(BadArgument, match="cannot read the server's keys"):
        ServerKeys.load(keys)
    secret.write_text((keys / "server.key").read_text())  # the public half only
    with pytest.raises(BadArgument, match="no secret key"):
        ServerKeys.load(keys)
    make_keys(keys, force=True)
    with pytest.raises(BadArgument, match="--allow"):
        ServerKeys.load(keys, tmp_path / "no allow-list")
    assert ServerKeys.load(keys).allowed == keys / "allowed"


def test_make_keys_refuses_bad_client_names_and_never_overwrites(tmp_path):
    for name in ("", "a b", "../x"):
        with pytest.raises(BadArgument, match="letters, digits"):
            make_keys(tmp_path, name)
    with pytest.raises(BadArgument, match="server's keypair"):
        make_keys(tmp_path, "server")
    make_keys(tmp_path, "brain")
    before = (tmp_path / "brain.key_secret").read_bytes()
    with pytest.raises(BadArgument, match="--force"):
        make_keys(tmp_path, "brain")
    assert (tmp_path / "brain.key_secret").read_bytes() == before


def test_a_taken_port_is_a_bad_argument_and_leaves_nothing_bound(robot):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        server = LinkServer(robot, f"tcp://127.0.0.1:{port}")
        with pytest.raises(BadArgument, match="no other server uses it"):
            server.start()
    assert server._ctx is None  # the sockets it had made are closed
    with LinkServer(robot, "tcp://127.0.0.1:0") as other:  # and serving still works
        assert other.port > 0


@pytest.fixture
def robot():
    import aibo_driver

    with aibo_driver.connect("emulator://?lockstep=1") as r:
        yield r

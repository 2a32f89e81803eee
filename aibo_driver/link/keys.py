"""Where ``aibo serve`` may listen, and its CURVE keys (the files ``aibo keys DIR`` makes).

Binding any address but loopback needs keys: with them the Link is encrypted and only clients
whose public key is in the allow-list directory get in.
"""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

import zmq.auth

from aibo_driver.url import CLIENT_KEY
from protocols.errors import BadArgument

__all__ = [
    "ALLOWED_DIR",
    "CLIENT_KEY",
    "SERVER_KEY",
    "ClientKeys",
    "ServerKeys",
    "check_bind",
    "is_loopback",
]

SERVER_KEY = "server"  # DIR/server.key (public) and DIR/server.key_secret
ALLOWED_DIR = "allowed"  # DIR/allowed/*.key: the public keys of the clients let in


def is_loopback(host: str) -> bool:
    """Whether ``host`` (a name or an address) is this machine only."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_bind(bind: str, keys: ServerKeys | None) -> tuple[str, int]:
    """``(host, port)`` of a ``tcp://HOST:PORT`` bind address; ValueError if it is malformed,
    or not loopback while ``keys`` is None (anyone on that network could drive the robot)."""
    parts = urlsplit(bind)
    if parts.scheme != "tcp" or not parts.hostname:
        raise ValueError(f"bind must be tcp://HOST:PORT, not {bind!r}")
    try:
        port = parts.port or 0
    except ValueError:
        raise ValueError(f"bad port in {bind!r}") from None
    if not is_loopback(parts.hostname) and keys is None:
        raise ValueError(
            f"refusing to bind {parts.hostname} without CURVE keys: anyone on that network "
            "could drive the robot. Make keys with `aibo keys DIR` and pass --keys DIR, or "
            "bind 127.0.0.1."
        )
    return parts.hostname, port


@dataclass(frozen=True, slots=True)
class ServerKeys:
    """CURVE keys of a server: its keypair and the directory of allowed client public keys."""

    public: bytes
    secret: bytes
    allowed: Path

    @classmethod
    def load(cls, directory: str | Path, allowed: str | Path | None = None) -> ServerKeys:
        """Read ``DIR/server.key_secret`` and use ``DIR/allowed`` (made by ``aibo keys DIR``)."""
        base = Path(directory)
        public, secret = zmq.auth.load_certificate(base / f"{SERVER_KEY}.key_secret")
        if secret is None:
            raise ValueError(f"{base / SERVER_KEY}.key_secret holds no secret key")
        allow = Path(allowed) if allowed is not None else base / ALLOWED_DIR
        if not allow.is_dir():
            raise ValueError(f"no allow-list directory {allow} (client public keys, *.key)")
        return cls(public, secret, allow)


@dataclass(frozen=True, slots=True)
class ClientKeys:
    """CURVE keys of a client: its keypair and the server's public key."""

    public: bytes
    secret: bytes
    server: bytes

    @classmethod
    def load(cls, directory: str | Path, client: str = CLIENT_KEY) -> ClientKeys:
        """Read ``DIR/<client>.key_secret`` and ``DIR/server.key`` (``aibo keys DIR``).

        Raises ``OSError`` if a file cannot be read and
        :class:`~protocols.errors.BadArgument` if the client file holds no secret key.
        """
        base = Path(directory)
        public, secret = zmq.auth.load_certificate(base / f"{client}.key_secret")
        server, _ = zmq.auth.load_certificate(base / f"{SERVER_KEY}.key")
        if secret is None:
            raise BadArgument(
                f"{base / client}.key_secret holds no secret key; make keys with `aibo keys DIR`"
            )
        return cls(public, secret, server)

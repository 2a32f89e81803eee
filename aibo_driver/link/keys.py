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

from aibo_driver.errors import BadArgument
from aibo_driver.url import CLIENT_KEY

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
    """Whether ``host`` (a name or an address) is this machine only; a name other than
    ``localhost`` is not (it may resolve to anything)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def check_bind(bind: str, keys: ServerKeys | None) -> tuple[str, int]:
    """``(host, port)`` of a ``tcp://HOST:PORT`` bind address (PORT 0 or none: ephemeral ports).

    Raises :class:`~aibo_driver.errors.BadArgument` if ``bind`` is malformed or its port is not
    0..65535, or if HOST is not loopback while ``keys`` is None (anyone on that network could
    drive the robot).
    """
    parts = urlsplit(bind) if isinstance(bind, str) else None
    if parts is None or parts.scheme != "tcp" or not parts.hostname:
        raise BadArgument(f"bind must be tcp://HOST:PORT (e.g. tcp://127.0.0.1:5555), not {bind!r}")
    try:
        port = parts.port or 0
    except ValueError:
        raise BadArgument(
            f"bad port in {bind!r}: the port must be a number 0..65535 (0: any free port)"
        ) from None
    if not is_loopback(parts.hostname) and keys is None:
        raise BadArgument(
            f"refusing to bind {parts.hostname} without CURVE keys: anyone on that network "
            "could drive the robot. Make keys with `aibo keys DIR` and pass --keys DIR, or "
            "bind 127.0.0.1."
        )
    return parts.hostname, port


def _certificate(path: Path, what: str, make: str) -> tuple[bytes, bytes | None]:
    """The (public, secret) keys of a ZeroMQ certificate file; ``secret`` is None in a public
    ``.key`` file. Raises :class:`~aibo_driver.errors.BadArgument` ("cannot read {what} ...;
    {make}") if the file is missing, unreadable or holds no public key."""
    try:
        return zmq.auth.load_certificate(path)
    except (OSError, ValueError) as err:  # missing or unreadable; no public key in it
        raise BadArgument(f"cannot read {what} ({err}); {make}") from None


@dataclass(frozen=True, slots=True)
class ServerKeys:
    """CURVE keys of a server: its keypair and the directory of allowed client public keys."""

    public: bytes
    secret: bytes
    allowed: Path

    @classmethod
    def load(cls, directory: str | Path, allowed: str | Path | None = None) -> ServerKeys:
        """Read ``DIR/server.key_secret`` and use ``DIR/allowed`` (made by ``aibo keys DIR``),
        or ``allowed`` if given.

        Raises :class:`~aibo_driver.errors.BadArgument` if the secret key file is missing, is not
        a ZeroMQ certificate or holds no secret key, or if the allow-list directory is missing.
        """
        base = Path(directory)
        path = base / f"{SERVER_KEY}.key_secret"
        make = f"make them with `aibo keys {base}`"
        public, secret = _certificate(path, f"the server's keys from {path}", make)
        if secret is None:
            raise BadArgument(f"{path} holds no secret key (is it a public .key file?); {make}")
        allow = Path(allowed) if allowed is not None else base / ALLOWED_DIR
        if not allow.is_dir():
            raise BadArgument(
                f"no allow-list directory {allow} (the public keys of the clients let in, "
                f"*.key); {make} or pass --allow DIR"
            )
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

        Raises :class:`~aibo_driver.errors.BadArgument` if a file is missing, is not a ZeroMQ
        certificate, or the client file holds no secret key.
        """
        base = Path(directory)
        make = f"make them with `aibo keys {base}`"
        what = f"the client's keys from {base}"
        public, secret = _certificate(base / f"{client}.key_secret", what, make)
        server, _ = _certificate(base / f"{SERVER_KEY}.key", what, make)
        if secret is None:
            raise BadArgument(f"{base / client}.key_secret holds no secret key; {make}")
        return cls(public, secret, server)

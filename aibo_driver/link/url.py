"""``link://HOST[:PORT][?keys=DIR&client=NAME&name=LABEL]`` URLs and a client's CURVE keys.

``keys=DIR`` names the files ``aibo keys DIR`` makes: ``DIR/client.key_secret`` (or
``DIR/NAME.key_secret`` with ``client=NAME``) and the server's public ``DIR/server.key``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from urllib.parse import parse_qsl, urlsplit

import zmq.auth

from aibo_driver.errors import BadUrl
from aibo_driver.link.keys import SERVER_KEY

__all__ = ["CLIENT_KEY", "DEFAULT_PORT", "ClientKeys", "LinkUrl", "parse_link_url"]

DEFAULT_PORT = 5555
CLIENT_KEY = "client"  # DIR/client.key_secret, made by `aibo keys DIR`
_URL_KEYS = {"keys", "client", "name"}
_URL_HELP = "use link://HOST[:PORT][?keys=DIR&client=NAME&name=LABEL] (default port 5555)"


@dataclass(frozen=True, slots=True)
class LinkUrl:
    """A parsed ``link://`` URL."""

    text: str
    host: str
    port: int
    keys: Path | None = None
    client: str = CLIENT_KEY
    name: str = ""

    @property
    def endpoint(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"tcp://{host}:{self.port}"


def parse_link_url(text: str) -> LinkUrl:
    """Parse a ``link://`` URL or raise :class:`BadUrl` saying what is wrong."""
    parts = urlsplit(text) if isinstance(text, str) else None
    if parts is None or parts.scheme.lower() != "link":
        raise BadUrl(str(text), f"not a link:// URL; {_URL_HELP}")
    if not parts.hostname:
        raise BadUrl(text, f"no host; {_URL_HELP}")
    try:
        port = parts.port or DEFAULT_PORT
    except ValueError:
        raise BadUrl(text, f"bad port; {_URL_HELP}") from None
    if parts.path not in ("", "/"):
        raise BadUrl(text, f"unexpected path {parts.path!r}; {_URL_HELP}")
    query = dict(parse_qsl(parts.query, keep_blank_values=True))
    unknown = sorted(set(query) - _URL_KEYS)
    if unknown:
        raise BadUrl(text, f"unknown option(s) {', '.join(unknown)}; {_URL_HELP}")
    keys = Path(query["keys"]).expanduser() if query.get("keys") else None
    return LinkUrl(
        text, parts.hostname, port, keys, query.get("client") or CLIENT_KEY, query.get("name", "")
    )


@dataclass(frozen=True, slots=True)
class ClientKeys:
    """CURVE keys of a client: its keypair and the server's public key."""

    public: bytes
    secret: bytes
    server: bytes

    @classmethod
    def load(cls, directory: str | Path, client: str = CLIENT_KEY) -> ClientKeys:
        """Read ``DIR/<client>.key_secret`` and ``DIR/server.key`` (``aibo keys DIR``)."""
        base = Path(directory)
        public, secret = zmq.auth.load_certificate(base / f"{client}.key_secret")
        server, _ = zmq.auth.load_certificate(base / f"{SERVER_KEY}.key")
        if secret is None:
            raise ValueError(f"{base / client}.key_secret holds no secret key")
        return cls(public, secret, server)

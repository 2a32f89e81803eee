"""``aibo serve URL`` and ``aibo keys DIR``: share a robot on the Aibo Link, and make its keys.

Two subcommands in one module, each an ``add_*_parser(subparsers)`` / ``run_*(args) -> int``
pair (wired into the ``aibo`` command by ``aibo_cli``):

* ``serve`` opens the robot URL and serves it (protocols/LINK.md) until Ctrl-C or SIGTERM.
  It binds loopback by default; any other address needs ``--keys``.
* ``keys`` writes CURVE keypairs (``zmq.curve_keypair``) as ZeroMQ certificate files readable
  by the owner only: the server's, a client's, and the server's allow-list entry for it.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
from pathlib import Path

import zmq

from aibo_driver.link.sessions import MAX_CLIENTS
from aibo_driver.url import CLIENT_KEY, LINK_PORT

__all__ = ["add_keys_parser", "add_serve_parser", "make_keys", "run_keys", "run_serve"]

_DEFAULT_BIND = f"tcp://127.0.0.1:{LINK_PORT}"


def _say(text: str) -> None:
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


# ------------------------------------------------------------------------------------- serve


def add_serve_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "serve",
        help="share a robot on the Aibo Link (ZeroMQ) for brains, recorders and viewers",
        description="Open URL and serve it on the Aibo Link; clients connect to link://HOST:PORT.",
    )
    p.add_argument("url", help="robot URL to serve: urbi://HOST, emulator://[?...], replay://FILE")
    p.add_argument(
        "--bind",
        default=_DEFAULT_BIND,
        help=f"ROUTER address; the streams use PORT+1 and PORT+2 (default {_DEFAULT_BIND}). "
        "Any address but loopback needs --keys",
    )
    p.add_argument("--keys", type=Path, help="CURVE keys directory made by `aibo keys DIR`")
    p.add_argument(
        "--allow", type=Path, help="directory of allowed client public keys (default KEYS/allowed)"
    )
    p.add_argument("--expiry", type=float, help="command expiry of the served robot (s)")
    p.add_argument(
        "--max-clients",
        type=int,
        default=MAX_CLIENTS,
        help="how many clients it knows at once; past that a new one is refused until one "
        f"leaves or goes quiet (default {MAX_CLIENTS})",
    )
    return p


def run_serve(args: argparse.Namespace) -> int:
    from aibo_driver import connect
    from aibo_driver.errors import AiboError
    from aibo_driver.link.keys import ServerKeys, check_bind
    from aibo_driver.link.server import LinkServer

    try:
        keys = ServerKeys.load(args.keys, args.allow) if args.keys else None
        check_bind(args.bind, keys)  # before opening the robot: fail fast
    except (OSError, ValueError) as err:
        sys.stderr.write(f"aibo serve: {err}\n")
        return 2
    try:
        robot = connect(args.url, expiry=args.expiry)
    except AiboError as err:
        sys.stderr.write(f"aibo serve: {err}\n")
        return 1
    done = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda *_: done.set())
    try:
        try:
            server = LinkServer(robot, args.bind, keys=keys, max_clients=args.max_clients)
            server.start()
        except AiboError as err:  # a port taken, an address not this machine's, a bad limit
            sys.stderr.write(f"aibo serve: {err}\n")
            return 2
        _say(
            f"serving {args.url} on {server.url} (streams :{server.stream_port}, camera "
            f":{server.camera_port}, {'CURVE' if keys else 'loopback, no encryption'}); "
            "Ctrl-C stops"
        )
        try:
            while not done.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
        server.stop()
    finally:
        signal.signal(signal.SIGTERM, previous)
        robot.close()
    return 0


# ------------------------------------------------------------------------------------- keys


def add_keys_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "keys",
        help="make CURVE keys for `aibo serve --keys` and link://...?keys= clients",
        description="Write DIR/server.key(_secret), DIR/NAME.key(_secret) and DIR/allowed/NAME.key "
        "(owner-only). Run again with --client NAME to add a client to the same server.",
    )
    p.add_argument("dir", type=Path, help="keys directory (created, mode 0700)")
    p.add_argument(
        "--client", default=CLIENT_KEY, help=f"name of the client keypair ({CLIENT_KEY})"
    )
    p.add_argument("--force", action="store_true", help="overwrite existing keys")
    return p


def run_keys(args: argparse.Namespace) -> int:
    try:
        written = make_keys(args.dir, args.client, force=args.force)
    except (OSError, ValueError) as err:
        sys.stderr.write(f"aibo keys: {err}\n")
        return 1
    for path in written:
        _say(f"wrote {path}")
    _say(
        f"serve with: aibo serve URL --bind tcp://0.0.0.0:{LINK_PORT} --keys {args.dir}\n"
        f"connect with: link://HOST:{LINK_PORT}?keys={args.dir}"
        + (f"&client={args.client}" if args.client != CLIENT_KEY else "")
        + f"  (a client machine needs {args.client}.key_secret and server.key)"
    )
    return 0


def make_keys(directory: Path, client: str = CLIENT_KEY, *, force: bool = False) -> list[Path]:
    """Write the server keypair (unless it exists), the ``client`` keypair and its allow-list
    entry; every directory 0700 and every file 0600. Returns the files written.

    Raises :class:`~aibo_driver.errors.BadArgument` if ``client`` is not a name of letters,
    digits, ``-`` and ``_``, is the server's, or has keys in ``directory`` already (unless
    ``force``); :class:`OSError` if ``directory`` cannot be written.
    """
    from aibo_driver.errors import BadArgument
    from aibo_driver.link.keys import ALLOWED_DIR, SERVER_KEY

    if not client or not client.replace("-", "").replace("_", "").isalnum():
        raise BadArgument(f"client name must be letters, digits, - and _: {client!r}")
    if client == SERVER_KEY:
        raise BadArgument(f"{SERVER_KEY!r} is the server's keypair; choose another client name")
    allowed = directory / ALLOWED_DIR
    for folder in (directory, allowed):
        folder.mkdir(mode=0o700, parents=True, exist_ok=True)
        folder.chmod(0o700)
    if (directory / f"{client}.key_secret").exists() and not force:
        raise BadArgument(
            f"{directory / client}.key_secret exists; use --force to replace it, or --client "
            "NAME for another client"
        )
    written = []
    if force or not (directory / f"{SERVER_KEY}.key_secret").exists():
        written += _keypair(directory, SERVER_KEY)
    written += _keypair(directory, client, allowed)
    return written


def _keypair(directory: Path, name: str, allowed: Path | None = None) -> list[Path]:
    public, secret = zmq.curve_keypair()
    files = [
        (directory / f"{name}.key", _certificate(public)),
        (directory / f"{name}.key_secret", _certificate(public, secret)),
    ]
    if allowed is not None:
        files.append((allowed / f"{name}.key", _certificate(public)))
    for path, text in files:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "w", encoding="ascii") as f:
            os.fchmod(f.fileno(), 0o600)  # also when the file existed with other modes
            f.write(text)
    return [path for path, _ in files]


def _certificate(public: bytes, secret: bytes | None = None) -> str:
    """A ZeroMQ certificate file (ZPL), as ``zmq.auth.load_certificate`` reads it."""
    kind = "secret" if secret else "public"
    lines = [
        f"#   ZeroMQ CURVE {kind} certificate, made by `aibo keys`.",
        "#   Keep secret certificates to their owner (mode 0600)." if secret else "#",
        "",
        "metadata",
        "curve",
        f'    public-key = "{public.decode("ascii")}"',
    ]
    if secret:
        lines.append(f'    secret-key = "{secret.decode("ascii")}"')
    return "\n".join(lines) + "\n"

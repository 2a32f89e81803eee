"""Options shared by the whole test tree (registered here so `pytest tests --robot URL` works)."""


def pytest_addoption(parser):
    parser.addoption(
        "--robot",
        default="emulator://",
        help="robot URL for tests/conformance: urbi://HOST[:PORT] for a real ERS-7, or "
        "emulator://[?...] for an embedded emulator (default)",
    )

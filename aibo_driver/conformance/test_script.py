"""URBI 1.0 script forms that real clients send (the URBI 1.0 tutorial, chapter 4; ROSURBI's
``tag << expr``), raw over the robot's own socket. A kernel that answers ``!!!`` for a form
skips its test, saying so: the reference leaves open which of them rev 153 accepts."""

import socket
import time

import pytest

from protocols.urbi import ErrorMessage, Message, UrbiDecoder

pytestmark = pytest.mark.urbi_only


class Raw:
    """A raw URBI connection: send script, read messages by tag."""

    def __init__(self, address: tuple[str, int]) -> None:
        self.sock = socket.create_connection(address, timeout=3.0)
        self.sock.settimeout(0.2)
        self.decoder = UrbiDecoder()
        self.messages: list[Message] = []
        self.until(lambda ms: any(m.tag == "ident" for m in ms))

    def until(self, done, timeout: float = 5.0) -> list[Message]:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not done(self.messages):
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            if not data:
                break
            self.decoder.feed(data)
            self.messages.extend(self.decoder.messages())
        return self.messages

    def tagged(self, tag: str, count: int = 1, timeout: float = 5.0) -> list[Message]:
        """The messages tagged ``tag`` once ``count`` have come (or an ``!!!`` one, or the
        timeout)."""

        def done(ms: list[Message]) -> bool:
            mine = [m for m in ms if m.tag == tag]
            return len(mine) >= count or any(isinstance(m, ErrorMessage) for m in mine)

        return [m for m in self.until(done, timeout) if m.tag == tag]

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def raw(address):
    conn = Raw(address)
    yield conn
    conn.close()


def refused(messages: list[Message], what: str) -> None:
    """Skip when the kernel answers ``!!!``: it does not take this form."""
    for m in messages:
        if isinstance(m, ErrorMessage):
            pytest.skip(f"this kernel refuses {what}: !!! {m.text}")


def test_tag_shift_expression_answers_under_the_tag(raw):
    raw.sock.sendall(b"confShift << 1 + 2;\n")
    got = raw.tagged("confShift")
    refused(got, "`tag << expr`")
    assert len(got) == 1 and got[0].value == 3.0, got


def test_camera_reconstruct_is_accepted_and_read_back(raw):
    # What image clients send before each session (reference §1.5), then an image.
    raw.sock.sendall(
        b"confRc: camera.reconstruct = 0; confRc: camera.format = 1;"
        b" confRc: camera.resolution = 0; confRc: camera.jpegfactor = 80;\n"
        b"confR0: camera.reconstruct; confRc: camera.reconstruct = 1; confR1: camera.reconstruct;\n"
        b"confRc: camera.reconstruct = 0; confImg: camera.val;\n"
    )
    replies = {tag: raw.tagged(tag) for tag in ("confR0", "confR1", "confImg")}
    refused([*raw.messages], "camera.reconstruct")
    assert [m.value for m in replies["confR0"]] == [0.0], replies
    assert [m.value for m in replies["confR1"]] == [1.0], replies
    (img,) = replies["confImg"]
    assert (img.format, img.width, img.height) == ("jpeg", 208, 160)

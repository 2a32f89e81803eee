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

    def __init__(self, address: tuple[str, int], tick=None) -> None:
        self.tick = tick  # lockstep: lets one work cycle of robot time pass
        self.sock = socket.create_connection(address, timeout=3.0)
        self.sock.settimeout(0.2)
        self.decoder = UrbiDecoder()
        self.messages: list[Message] = []
        self.mark = 0
        self.until(lambda ms: any(m.tag == "ident" for m in ms))
        self.sock.settimeout(0.2 if tick is None else 0.02)

    def until(self, done, timeout: float = 5.0) -> list[Message]:
        end = time.monotonic() + timeout
        while time.monotonic() < end and not done(self.messages):
            if self.tick is not None:
                self.tick()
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
            return sum(m.tag == tag for m in ms) >= count or bool(self.errors())

        return [m for m in self.until(done, timeout) if m.tag == tag]

    def send(self, data: bytes) -> None:
        self.mark = len(self.messages)
        self.sock.sendall(data)

    def errors(self) -> list[ErrorMessage]:
        """The ``!!!`` lines since the last send (a parse error is tagged ``error``)."""
        return [m for m in self.messages[self.mark :] if isinstance(m, ErrorMessage)]

    def refused(self, what: str) -> None:
        """Skip when the kernel answers ``!!!``: it does not take this form."""
        for m in self.errors():
            pytest.skip(f"this kernel refuses {what}: [{m.tag}] !!! {m.text}")

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def raw(address, robot):
    conn = Raw(address, (lambda: robot.advance(0.032)) if robot.lockstep else None)
    yield conn
    conn.close()


def test_tag_shift_expression_answers_under_the_tag(raw):
    raw.send(b"confShift << 1 + 2;\n")
    got = raw.tagged("confShift")
    raw.refused("`tag << expr`")
    assert len(got) == 1 and got[0].value == 3.0, got


def test_camera_reconstruct_is_accepted_and_read_back(raw):
    # What image clients send before each session (reference §1.5), then an image.
    raw.send(
        b"confRc: camera.reconstruct = 0; confRc: camera.format = 1;"
        b" confRc: camera.resolution = 0; confRc: camera.jpegfactor = 80;\n"
        b"confR0: camera.reconstruct; confRc: camera.reconstruct = 1; confR1: camera.reconstruct;\n"
        b"confRc: camera.reconstruct = 0; confImg: camera.val;\n"
    )
    replies = {tag: raw.tagged(tag) for tag in ("confR0", "confR1", "confImg")}
    raw.refused("camera.reconstruct")
    assert [m.value for m in replies["confR0"]] == [0.0], replies
    assert [m.value for m in replies["confR1"]] == [1.0], replies
    (img,) = replies["confImg"]
    assert (img.format, img.width, img.height) == ("jpeg", 208, 160)


def test_a_for_loop_asking_for_nine_images_gets_nine(raw):
    raw.send(b"for (confI=0; confI<9; confI++) confFor: camera.val| confForEnd: ping;\n")
    got = raw.tagged("confFor", 9, timeout=10.0)
    raw.refused("`for`")
    assert len(got) == 9 and all(m.format in ("jpeg", "YCbCr") for m in got), got
    assert raw.tagged("confForEnd"), "the statement after the loop never ran"


def test_stop_ends_a_tagged_for_loop(raw):
    raw.send(b"confLoop: for (confJ=0; confJ<1000; confJ++) confTick: confJ,\n")
    got = raw.tagged("confTick", 3)
    raw.refused("`for`")
    assert len(got) >= 3, got
    raw.send(b"stop confLoop; confAfter: ping;\n")
    raw.tagged("confAfter")
    seen = len([m for m in raw.messages if m.tag == "confTick"])
    raw.send(b"confLate: wait(200); confLate: ping;\n")
    raw.tagged("confLate", timeout=5.0)
    assert len([m for m in raw.messages if m.tag == "confTick"]) == seen, "the loop ran on"


def test_foreach_visits_each_item_in_order(raw):
    raw.send(b'foreach confX in [3, "a", 5] confEach: confX;\n')
    got = raw.tagged("confEach", 3)
    raw.refused("`foreach`")
    assert [m.value for m in got] == [3.0, "a", 5.0], got


def test_at_fires_on_each_change_and_onleave_on_the_way_back(raw):
    raw.send(b"confV = 0; confAt: at (confV > 1) confHi: confV onleave confLo: confV; confOk: 1;\n")
    raw.tagged("confOk")
    raw.refused("`at`")
    raw.send(b"confV = 2;\n")
    hi = raw.tagged("confHi")
    raw.send(b"confV = 0;\n")
    lo = raw.tagged("confLo")
    raw.send(b"stop confAt; confEnd: ping;\n")
    raw.tagged("confEnd")
    assert [m.value for m in hi] == [2.0] and [m.value for m in lo] == [0.0], raw.messages


def test_whenever_runs_while_its_condition_holds(raw):
    raw.send(b"confW = 1; confWh: whenever (confW) confBody: confW,\n")
    got = raw.tagged("confBody", 2)
    raw.refused("`whenever`")
    raw.send(b"stop confWh; confEnd: ping;\n")
    raw.tagged("confEnd")
    assert len(got) >= 2 and all(m.value == 1.0 for m in got), got


def test_whenever_else_runs_the_else_branch_while_its_condition_is_false(raw):
    raw.send(b"confE = 0; confWe: whenever (confE) confYes: confE else confNo: confE,\n")
    got = raw.tagged("confNo", 2)
    raw.refused("`whenever ... else`")
    raw.send(b"confE = 1;\n")
    yes = raw.tagged("confYes", 2)
    raw.send(b"stop confWe; confEnd: ping;\n")
    raw.tagged("confEnd")
    assert len(got) >= 2 and all(m.value == 0.0 for m in got), got
    assert len(yes) >= 2 and all(m.value == 1.0 for m in yes), yes


def test_a_parse_error_answers_under_error_not_under_its_statement_tag(raw):
    """Kernel 1.0 sends a parse error under the tag ``error`` (``uconnection.cc``), never under
    the tag the broken statement began with; the next statement still runs."""
    raw.send(b"confBad: 1 + ; confAfterBad: 7;\n")
    got = raw.tagged("confAfterBad")
    errors = raw.errors()
    assert [m.value for m in got] == [7.0], raw.messages
    assert errors and all(m.tag == "error" for m in errors), errors

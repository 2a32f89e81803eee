"""Robot URLs: what users type, and clear errors for what they get wrong."""

import pytest

from aibo_driver.errors import BadUrl, PersistentError
from aibo_driver.url import URBI_PORT, parse_url, scheme_of


def test_urbi_url_defaults_to_port_54000():
    url = parse_url("urbi://192.168.1.20")
    assert (url.scheme, url.host, url.port) == ("urbi", "192.168.1.20", URBI_PORT)
    assert not url.lockstep


def test_urbi_url_with_port_and_options():
    url = parse_url(
        "urbi://aibo.local:54001?lockstep=1&expiry=0.3&camera=YCbCr&resolution=2&fps=10"
    )
    assert (url.host, url.port, url.lockstep) == ("aibo.local", 54001, True)
    assert (url.expiry, url.camera, url.resolution, url.fps) == (0.3, "YCbCr", 2, 10.0)


def test_emulator_url_options_become_emulator_arguments():
    url = parse_url("emulator://?light=dim&seed=3&speed=2.5&lockstep=1")
    assert url.scheme == "emulator" and url.lockstep
    assert url.emulator == {"lockstep": True, "light": "dim", "seed": 3, "speed": 2.5}


def test_bare_emulator_url():
    url = parse_url("emulator://")
    assert url.emulator == {"lockstep": False} and url.expiry == 0.5 and url.camera == "jpeg"


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("", "empty"),
        ("tcp://host", "unknown scheme"),
        ("urbi://", "no host"),
        ("urbi://host:notaport", "bad port"),
        ("urbi://host/path", "unexpected path"),
        ("emulator://host", "no host or path"),
        ("emulator://?light=purple", "light"),
        ("emulator://?seed=x", "not a number"),
        ("emulator://?speed=0", "speed must be > 0"),
        ("emulator://?lockstep=maybe", "not 0 or 1"),
        ("emulator://?colour=red", "unknown option"),
        ("urbi://host?seed=3", "unknown option"),  # emulator knobs make no sense on a robot
        ("emulator://?seed=1&seed=2", "given twice"),
        ("urbi://h?expiry=100", "expiry"),
        ("urbi://h?resolution=7", "resolution"),
        ("urbi://h?camera=png", "camera"),
        ("urbi://h?fps=60", "fps"),
    ],
)
def test_bad_urls_raise_a_persistent_error_saying_what_to_fix(text, words):
    with pytest.raises(BadUrl) as info:
        parse_url(text)
    assert isinstance(info.value, PersistentError)
    assert words in str(info.value)
    for scheme in ("urbi://HOST", "emulator://", "link://HOST", "replay://FILE"):
        assert scheme in str(info.value)  # the hint names every kind of robot URL


@pytest.mark.parametrize(
    ("text", "scheme"),
    [
        ("urbi://h", "urbi"),
        ("EMULATOR://", "emulator"),
        ("link://127.0.0.1:5555", "link"),
        ("replay:///tmp/run.mcap?speed=max", "replay"),
    ],
)
def test_every_backend_scheme_is_known(text, scheme):
    assert scheme_of(text) == scheme


@pytest.mark.parametrize("text", ["", "tcp://host", "http://aibo.local"])
def test_an_unknown_scheme_is_a_bad_url(text):
    with pytest.raises(BadUrl):
        scheme_of(text)


@pytest.mark.parametrize("text", ["link://127.0.0.1:5555", "replay://run.mcap"])
def test_parse_url_sends_link_and_replay_urls_to_connect(text):
    with pytest.raises(BadUrl, match=r"not an URBI robot; aibo_driver.connect\(\) opens it"):
        parse_url(text)

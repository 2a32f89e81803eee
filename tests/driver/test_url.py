"""Robot URLs: what users type, and clear errors for what they get wrong."""

from pathlib import Path

import pytest

from aibo_driver.errors import BadUrl, PersistentError
from aibo_driver.urbi.embedded import emulator_options
from aibo_driver.url import (
    LINK_PORT,
    URBI_PORT,
    parse_link_url,
    parse_replay_url,
    parse_url,
    scheme_of,
)
from emulator.options import EmulatorOptions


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


def test_emulator_url_options_become_emulator_options():
    url = parse_url("emulator://?light=dim&seed=3&speed=2.5&lockstep=1&small_write_delay=0.1")
    assert url.scheme == "emulator" and url.lockstep
    assert url.emulator == {"light": "dim", "seed": "3", "speed": "2.5", "small_write_delay": "0.1"}
    assert emulator_options(url) == EmulatorOptions(
        seed=3, light="dim", speed=2.5, lockstep=True, small_write_delay=0.1
    )
    assert emulator_options(parse_url("emulator://?bandwidth=2e6")).bandwidth == 2e6


def test_bare_emulator_url():
    url = parse_url("emulator://")
    assert url.emulator == {} and url.expiry == 0.5 and url.camera == "jpeg"
    assert emulator_options(url) == EmulatorOptions()


def _emulator(text):
    # The driver's part of an emulator:// URL is checked by parse_url, the emulator's options
    # when it starts: both are BadUrl errors.
    return emulator_options(parse_url(text))


@pytest.mark.parametrize(
    ("parse", "text", "words"),
    [
        (parse_url, "", "empty"),
        (parse_url, "tcp://host", "unknown scheme"),
        (parse_url, "urbi://", "no host"),
        (parse_url, "urbi://host:notaport", "bad port"),
        (parse_url, "urbi://host/path", "unexpected path"),
        (parse_url, "emulator://host", "no host or path"),
        (parse_url, "emulator://?lockstep=maybe", "not 0 or 1"),
        # emulator knobs make no sense on a robot
        (parse_url, "urbi://host?seed=3", "unknown option"),
        (parse_url, "emulator://?seed=1&seed=2", "given twice"),
        (parse_url, "urbi://h?expiry=100", "expiry"),
        (parse_url, "urbi://h?resolution=7", "resolution"),
        (parse_url, "urbi://h?camera=png", "camera"),
        (parse_url, "urbi://h?fps=60", "fps"),
        (parse_url, "urbi://h?stale=0.01", "stale must be 0 (never) or between 0.05 and 60"),
        (parse_url, "urbi://h?stale=x", "stale='x' is not a number"),
        (parse_url, "emulator://?lockstep=1&stale=0.3", "lockstep=1 never goes stale"),
        (parse_url, "emulator://?frames=fetch", "frames=fetch needs lockstep=1"),
        (parse_url, "urbi://h?frames=fetch", "frames=fetch needs lockstep=1"),
        (parse_url, "emulator://?lockstep=1&frames=lazy", "frames='lazy'; use stream or fetch"),
        (parse_url, "emulator://?lockstep=1&frames=fetch&camera=off", "needs a camera"),
        (parse_url, "emulator://?lockstep=1&firmware=tekkotsu&frames=fetch", "an URBI robot"),
        (parse_url, "tekkotsu://h?lockstep=1&frames=fetch", "unknown option(s) frames"),
        (_emulator, "emulator://?light=purple", "light='purple'; use bright or dim"),
        (_emulator, "emulator://?seed=x", "seed='x' is not an integer >= 0"),
        (_emulator, "emulator://?seed=-1", "seed must be an integer >= 0"),
        (_emulator, "emulator://?speed=0", "speed must be a number > 0"),
        (_emulator, "emulator://?speed=nan", "speed must be a number > 0"),
        (_emulator, "emulator://?bandwidth=0", "bandwidth must be a number > 0"),
        (_emulator, "emulator://?small_write_delay=11", "small_write_delay must be a number >= 0"),
        (_emulator, "emulator://?colour=red", "unknown option(s) colour; known: ['bandwidth'"),
        (parse_link_url, "urbi://h", "not a link:// URL"),
        (parse_link_url, "link://", "no host"),
        (parse_link_url, "link://h:port", "bad port"),
        (parse_link_url, "link://h/x", "unexpected path"),
        (parse_link_url, "link://h?colour=red", "colour; known: ['client', 'keys', 'name']"),
        (parse_link_url, "link://h?name=a&name=b", "name given twice"),
        (parse_replay_url, "urbi://h", "not a replay:// URL"),
        (parse_replay_url, "replay://", "no file"),
        (parse_replay_url, "replay://run.mcap?speed=fast", "speed='fast'"),
        (parse_replay_url, "replay://run.mcap?speed=2000", "0 < X <= 1000"),
        (parse_replay_url, "replay://run.mcap?loop=1", "unknown option(s) loop; known: ['speed']"),
    ],
)
def test_bad_urls_raise_a_persistent_error_saying_what_to_fix(parse, text, words):
    with pytest.raises(BadUrl) as info:
        parse(text)
    assert isinstance(info.value, PersistentError)
    assert words in str(info.value)
    for scheme in ("urbi://HOST", "tekkotsu://HOST", "emulator://", "link://HOST", "replay://FILE"):
        assert scheme in str(info.value)  # the hint names every kind of robot URL
    if parse is parse_link_url:
        assert "link://HOST[:PORT][?keys=DIR" in str(info.value)


@pytest.mark.parametrize(
    ("text", "scheme"),
    [
        ("urbi://h", "urbi"),
        ("tekkotsu://h", "tekkotsu"),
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
    with pytest.raises(BadUrl, match=r"not a robot URL; aibo_driver.connect\(\) opens it"):
        parse_url(text)


def test_link_urls():
    url = parse_link_url("link://aibo.local?keys=~/k&client=alice&name=lab")
    assert (url.host, url.port, url.client, url.name) == ("aibo.local", LINK_PORT, "alice", "lab")
    assert url.keys == Path("~/k").expanduser() and url.endpoint == "tcp://aibo.local:5555"
    bare = parse_link_url("link://[::1]:6000")
    assert (bare.keys, bare.client, bare.endpoint) == (None, "client", "tcp://[::1]:6000")


def test_replay_urls():
    assert parse_replay_url("replay://a%20dir/run.mcap").path == "a dir/run.mcap"
    assert parse_replay_url("replay:///tmp/run.mcap?speed=max").speed is None
    assert parse_replay_url("replay:///tmp/run.mcap?speed=4").speed == 4.0
    assert parse_replay_url("replay:///tmp/run.mcap").speed == 1.0


def test_tekkotsu_urls_name_the_controller_gui_port_and_the_layout():
    url = parse_url("tekkotsu://aibo.local")
    assert (url.scheme, url.firmware, url.host, url.port, url.layout) == (
        "tekkotsu", "tekkotsu", "aibo.local", 10020, "4.0",
    )  # fmt: skip
    url = parse_url("tekkotsu://10.0.0.5:10120?layout=2005&lockstep=1&camera=YCbCr")
    assert (url.port, url.layout, url.lockstep, url.camera, url.stale) == (
        10120, "2005", True, "YCbCr", None,
    )  # fmt: skip


def test_an_emulator_url_chooses_its_firmware():
    assert parse_url("emulator://").firmware == "urbi"
    url = parse_url("emulator://?firmware=tekkotsu&seed=3&layout=2005&lockstep=1")
    assert (url.firmware, url.layout, url.lockstep, url.emulator) == (
        "tekkotsu", "2005", True, {"seed": "3"},
    )  # fmt: skip
    assert parse_url("emulator://?layout=x").emulator == {"layout": "x"}  # URBI's to check


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("tekkotsu://h?pipeline=1&lockstep=1", "unknown option(s) pipeline"),
        ("tekkotsu://h?layout=3.0", "layout='3.0'"),
        ("tekkotsu://h?seed=1", "unknown option(s) seed"),
        ("emulator://?firmware=openr", "firmware='openr'"),
        ("emulator://?firmware=tekkotsu&process=1", "process=1 (and pipeline=1) need"),
        ("emulator://?firmware=tekkotsu&lockstep=1&pipeline=1", "pipeline=1 needs an URBI"),
    ],
)
def test_bad_tekkotsu_urls_say_what_is_wrong(text, words):
    with pytest.raises(BadUrl) as info:
        parse_url(text)
    assert words in str(info.value)


def test_frames_fetch_is_a_lockstep_urbi_option_and_stream_the_default():
    assert parse_url("emulator://?lockstep=1").frames == "stream"
    url = parse_url("emulator://?lockstep=1&pipeline=1&frames=fetch&seed=2")
    assert url.frames == "fetch" and "frames" not in url.emulator  # the driver's, not the world's
    assert parse_url("urbi://127.0.0.1:54001?lockstep=1&frames=fetch").frames == "fetch"

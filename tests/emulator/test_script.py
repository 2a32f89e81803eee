"""The client-script parser: statements, BIN uploads, typed errors, resync, any split, fuzz."""

from __future__ import annotations

import itertools

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from protocols.errors import ProtocolError
from protocols.urbi import commands
from protocols.urbi.script import ScriptError, ScriptParser, drain, parse_script
from protocols.urbi.syntax import (
    Assign,
    At,
    Binary,
    BinOp,
    Block,
    Call,
    DeviceSwitch,
    Every,
    ExprStatement,
    For,
    Foreach,
    Keyword,
    ListLit,
    Loop,
    Name,
    Number,
    Parallel,
    Statement,
    Stop,
    Strict,
    String,
    Tagged,
    Unary,
    Unsupported,
    Whenever,
)


def bodies(data: bytes) -> list:
    return [x.body if isinstance(x, Statement) else x for x in parse_script(data)]


def outcome(items: list) -> list:
    """Comparable form: statements as trees, errors as (reason, offset)."""
    return [(x.reason, x.offset) if isinstance(x, ScriptError) else x for x in items]


def parse_in_pieces(data: bytes, cuts: list[int], **caps: int) -> list:
    parser = ScriptParser(**caps)
    out: list = []
    bounds = [0, *sorted(set(c % (len(data) + 1) for c in cuts)), len(data)]
    for a, b in itertools.pairwise(bounds):
        parser.feed(data[a:b])
        out.extend(drain(parser))
    return out


def test_the_statements_official_clients_send() -> None:
    script = (
        b"motor on;\n"
        b"pos: headPan.val;\n"
        b"headPan.val = 15 time:1000;\n"
        b"loop {uimg: camera.val; noop},\n"
        b"loop usound: micro.val,\n"
        b"looptag: loop {legLF1: legLF1.val& mouth: mouth.val},\n"
        b"stop looptag;\n"
        b"uping:ping;\n"
    )
    got = bodies(script)
    assert got[0] == DeviceSwitch(("motor",), "on")
    assert got[1] == Tagged("pos", ExprStatement(Name(("headPan", "val"))))
    assert got[2] == Assign(("headPan", "val"), Number(15.0), (("time", Number(1000.0)),))
    uimg = Tagged("uimg", ExprStatement(Name(("camera", "val"))))
    assert got[3] == Loop(Block(((uimg, ";"), (Keyword("noop"), ";"))))
    assert got[4] == Loop(Tagged("usound", ExprStatement(Name(("micro", "val")))))
    assert got[5] == Tagged(
        "looptag",
        Loop(
            Block(
                (
                    (
                        Parallel(
                            (
                                Tagged("legLF1", ExprStatement(Name(("legLF1", "val")))),
                                Tagged("mouth", ExprStatement(Name(("mouth", "val")))),
                            )
                        ),
                        ";",
                    ),
                )
            )
        ),
    )
    assert got[6] == Stop("looptag")
    assert got[7] == Tagged("uping", Keyword("ping"))
    terms = [s.terminator for s in parse_script(script)]
    assert terms == [";", ";", ";", ",", ",", ",", ";", ";"]


def test_time_units_are_milliseconds() -> None:
    (stmt,) = bodies(b"robot.walkspeed = 1s;")
    assert stmt == Assign(("robot", "walkspeed"), Number(1000.0))
    (stmt,) = bodies(b"every (500ms) x,")
    assert isinstance(stmt, Every) and stmt.period == Number(500.0)


def test_binary_upload_takes_exactly_n_raw_bytes() -> None:
    payload = b";\n}{\"BIN 3 x;" + bytes(range(256))
    data = commands.upload("speaker", payload, channels=2) + b"t: ping;"
    (upload, ping) = parse_script(data)
    assert isinstance(upload, Statement) and isinstance(ping, Statement)
    assign = upload.body
    assert isinstance(assign, Assign) and assign.target == ("speaker", "val")
    assert assign.value == Binary(len(payload), ("raw", 2.0, 16000.0, 16.0, 1.0), payload)
    assert ping.body == Tagged("t", Keyword("ping"))
    assert ping.offset == len(data) - len(b"t: ping;")


def test_commands_built_by_the_codec_parse() -> None:
    built = [
        commands.assign("headTilt", -10.5, speed=20),
        commands.read("accelX", "ax"),
        commands.motor(False),
        commands.loop("cam", "camera.val"),
        commands.every("sens", 32, "a: accelX.val; b: pawLF.val"),
        commands.stop("cam"),
        commands.ping("p"),
        commands.call("robot.walk", 2000, tag="w", terminator=","),
        commands.call("emulator.advance", 320, tag="adv"),
    ]
    for data in built:
        (item,) = parse_script(data)
        assert isinstance(item, Statement), (data, item)
    (walk,) = bodies(built[7])
    assert walk == Tagged("w", ExprStatement(Call(("robot", "walk"), (Number(2000.0),))))


def test_strings_and_comments_hide_terminators() -> None:
    got = bodies(b'x = "a;b,\\"c"; // y;\n /* z; */ # w;\n q;')
    assert got[0] == Assign(("x",), String('a;b,"c'))
    assert got[1] == ExprStatement(Name(("q",)))


def test_parse_error_is_typed_with_offset_and_the_next_statement_survives() -> None:
    items = parse_script(b"ok;  1 + ;  next;")
    assert isinstance(items[0], Statement)
    err = items[1]
    assert isinstance(err, ScriptError) and isinstance(err, ProtocolError)
    assert err.offset == 9  # the ';' that came too early
    assert items[2].body == ExprStatement(Name(("next",)))


def test_stray_closer_resyncs_at_the_next_separator() -> None:
    items = parse_script(b"a); b;")
    assert isinstance(items[0], ScriptError) and items[0].offset == 1
    assert items[1].body == ExprStatement(Name(("b",)))
    items = parse_script(b"x)}]\nheadPan;")
    assert isinstance(items[0], ScriptError)
    assert items[1].body == ExprStatement(Name(("headPan",)))


def test_overlong_statement_fails_at_the_cap_and_resyncs_on_newline() -> None:
    parser = ScriptParser(max_statement=64)
    parser.feed(b"{" + b"a " * 100 + b"\nok;")
    with pytest.raises(ScriptError) as info:
        parser.next_statement()
    assert info.value.offset == 64
    assert parser.next_statement().body == ExprStatement(Name(("ok",)))
    assert parser.next_statement() is None


def test_nesting_is_bounded() -> None:
    (err, ok) = parse_script(b"(" * 100 + b"\nfine;")
    assert isinstance(err, ScriptError) and "nesting" in err.reason
    assert ok.body == ExprStatement(Name(("fine",)))
    (err,) = parse_script(b"loop " * 200 + b"x;")
    assert isinstance(err, ScriptError) and "nested" in err.reason


def test_oversized_binary_is_skipped_without_storing_it() -> None:
    parser = ScriptParser(max_binary=10)
    parser.feed(b"speaker.val = BIN 1000 raw 1 16000 16 1;")
    with pytest.raises(ScriptError, match="exceeds"):
        parser.next_statement()
    parser.feed(b"\x00;" * 500)  # the 1000 payload bytes, full of terminators
    assert parser.next_statement() is None
    assert parser.buffered == 0
    parser.feed(b"t: ping;")
    assert parser.next_statement().body == Tagged("t", Keyword("ping"))


def test_unmodelled_keywords_are_recognised_not_misparsed() -> None:
    got = bodies(b"{stopif (x > 1) {a; b}; y}; function f(x) {x};")
    assert got[0] == Block(((Unsupported("stopif"), ";"), (ExprStatement(Name(("y",))), ";")))
    assert got[1] == Unsupported("function")


def test_a_stray_quote_ends_at_the_newline() -> None:
    (err, ok) = parse_script(b'x = "oops\nok;')
    assert isinstance(err, ScriptError) and "newline" in err.reason
    assert ok.body == ExprStatement(Name(("ok",)))


def test_bad_bytes_and_long_tags_are_errors() -> None:
    (err,) = parse_script(b"\xff\x00;")
    assert isinstance(err, ScriptError) and err.offset == 0
    (err,) = parse_script(b"t" * 65 + b": ping;")
    assert isinstance(err, ScriptError) and "tag" in err.reason


# ----------------------------------------------------------------------------- properties

_SNIPPETS = [
    b"motor on;",
    b"pos: headPan.val;",
    b"headPan.val = -15.5 time:1s;",
    b"loop {uimg: camera.val; noop},",
    b'x = "a;b\\"}";',
    b"// comment ; here\n",
    b"/* block ; */ y;",
    b"# hash ;\n",
    b"every (100) { a: accelX; b: pawLF },",
    b"speaker.val = BIN 5 raw 1 16000 16 1;\x00;\n{}",
    b"speaker.val = BIN 40 raw 1 16000 16 1;" + b";" * 40,
    b"1 + ;",
    b"a));",
    b"robot.walk(-2000) & robot.turn(100) | noop,",
    b"{{{{",
    b"\xff\xfe;",
    b"\n",
    b"stop uimg;",
    b'"unterminated',
    b"for (i=0; i<3; i++) img: camera.val| noop;",
    b"foreach x in [1, 2] t: x,",
    b"loop cam << camera.val,",
    b"m: at (pawLF ~ 1s) {a: 1} onleave b: 2;",
    b"whenever (x) y,",
]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    parts=st.lists(st.sampled_from(_SNIPPETS), max_size=12),
    cuts=st.lists(st.integers(min_value=0, max_value=10_000), max_size=8),
)
def test_any_split_gives_the_same_statements(parts: list[bytes], cuts: list[int]) -> None:
    data = b"".join(parts)
    caps = {"max_statement": 48, "max_binary": 16}
    whole = parse_in_pieces(data, [], **caps)
    assert outcome(parse_in_pieces(data, cuts, **caps)) == outcome(whole)


@settings(max_examples=300, deadline=None)
@given(data=st.binary(max_size=400), cuts=st.lists(st.integers(0, 1000), max_size=6))
def test_random_bytes_only_raise_the_typed_error(data: bytes, cuts: list[int]) -> None:
    caps = {"max_statement": 40, "max_binary": 32}
    items = parse_in_pieces(data, cuts, **caps)  # any other exception fails the test
    assert all(isinstance(x, Statement | ScriptError) for x in items)
    assert outcome(items) == outcome(parse_in_pieces(data, [], **caps))


@settings(max_examples=100, deadline=None)
@given(chunks=st.lists(st.binary(min_size=1, max_size=300), min_size=1, max_size=30))
def test_memory_stays_bounded(chunks: list[bytes]) -> None:
    parser = ScriptParser(max_statement=100, max_binary=200)
    for chunk in chunks:
        parser.feed(chunk)
        while True:
            try:
                if parser.next_statement() is None:
                    break
            except ScriptError:
                pass
        assert parser.buffered < 200


# ----------------------------------------------------------------------------- parse cache


class _Uncached(ScriptParser):
    """The parser with its cache switched off: the reference the cached parser must match."""

    def _from_cache(self, text: str, offset: int) -> bool:
        return False


def _all(parser: ScriptParser, data: bytes) -> list:
    parser.feed(data)
    return drain(parser)


_TAGS = [b"drvR1", b"drvR2", b"t", b"_x9", b"loop", b"T" * 64, b"T" * 65]
_RESTS = [
    b" emulator.advance(32);\n",
    b"headPan.val;",
    b" x | y;",
    b"x & y | z,",
    b" u: v: accelX;",
    b"loop {a: accelX; noop},",
    b" ;",
    b" speaker.val = BIN 3 raw 1 16000 16 1;abc",
    b" 1 + ;",
    b"/* c */ x;",
]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(
        st.tuples(
            st.integers(0, len(_TAGS) - 1),
            st.sampled_from([b":", b" :", b"\n: ", b""]),  # no colon: an untagged statement
            st.sampled_from(_RESTS + _SNIPPETS),
        ),
        max_size=12,
    )
)
def test_the_parse_cache_gives_what_parsing_gives(parts: list[tuple[int, bytes, bytes]]) -> None:
    # Each statement comes again under the next tag, so every cached tree is reused.
    def script(shift: int) -> bytes:
        return b"".join(
            (_TAGS[(i + shift) % len(_TAGS)] + sep if sep else b"") + rest
            for i, sep, rest in parts
        )

    data = script(0) + script(1) + script(0)
    caps = {"max_statement": 200, "max_binary": 16}
    assert outcome(_all(ScriptParser(**caps), data)) == outcome(_all(_Uncached(**caps), data))


def test_a_repeated_request_with_a_fresh_tag_gets_its_own_tag_and_offset() -> None:
    first, second = parse_script(b"drvR1: emulator.advance(32);drvR22: emulator.advance(32);")
    advance = ExprStatement(Call(("emulator", "advance"), (Number(32.0),)))
    assert first == Statement(Tagged("drvR1", advance), ";", 0)
    assert second == Statement(Tagged("drvR22", advance), ";", 28)


def test_the_parse_cache_is_bounded() -> None:
    from protocols.urbi.script import PARSE_CACHE_SIZE

    parser = ScriptParser()
    statements = _all(parser, b"".join(b"x%d;" % i for i in range(PARSE_CACHE_SIZE + 50)))
    assert len(statements) == PARSE_CACHE_SIZE + 50
    assert len(parser._cache) == PARSE_CACHE_SIZE


def test_tag_shift_is_another_spelling_of_tag_colon() -> None:
    cam = Tagged("cam", ExprStatement(Name(("camera", "val"))))
    assert bodies(b"loop cam << camera.val,cam<<camera.val;") == [Loop(cam), cam]
    assert bodies(b"a: b << c;") == [Tagged("a", Tagged("b", ExprStatement(Name(("c",)))))]
    # Only two adjacent '<' make the operator; anything else fails as it did before.
    for text, offset in ((b"a < < b;", 4), (b"a: <b;", 3), (b"a << <b;", 5), (b"a << ;", 5)):
        (err,) = parse_script(text)
        assert isinstance(err, ScriptError) and err.offset == offset, text
    (err,) = parse_script(b"t" * 65 + b" << ping;")
    assert isinstance(err, ScriptError) and "tag" in err.reason


def test_for_and_foreach_as_the_urbi_tutorial_writes_them() -> None:
    i = Name(("i",))
    img = Tagged("img", ExprStatement(Name(("camera", "val"))))
    step = Assign(("i",), BinOp("+", i, Number(1.0)))
    loop = For(Assign(("i",), Number(0.0)), BinOp("<", i, Number(9.0)), step, img)
    got = bodies(b"for (i=0; i<9; i++) img: camera.val| noop;")
    assert got == [Strict((loop, Keyword("noop")))]
    (down,) = bodies(b"for (i = 10; i > 0; i -= 2.5) {a; b},")
    assert down.step == Assign(("i",), BinOp("-", i, Number(2.5)))
    assert bodies(b"for (;1;) x;") == [For(None, Number(1.0), None, ExprStatement(Name(("x",))))]
    (each,) = bodies(b'foreach x in [1, "a"] t: x;')
    assert each == Foreach(
        ("x",), ListLit((Number(1.0), String("a"))), Tagged("t", ExprStatement(Name(("x",))))
    )


@pytest.mark.parametrize(
    ("text", "offset"),
    [
        (b"for (i=0; i<3) x;", 13),  # a head needs three parts
        (b"for (i=0; i<3; 3++) x;", 16),  # only a name steps
        (b"foreach 3 in x y;", 8),
        (b"foreach x [1] y;", 10),
        (b"i++;", 1),  # the step forms are taken in a for head only
    ],
)
def test_bad_for_and_foreach_heads_are_parse_errors(text: bytes, offset: int) -> None:
    (err,) = parse_script(text)
    assert isinstance(err, ScriptError) and err.offset == offset


def test_at_and_whenever_as_urbi_ini_writes_them() -> None:
    (switch,) = bodies(b"motorswitch:at ((chinSensor > 0) && (!pawRF) ~ 2s) motors switch;")
    cond = BinOp("&&", BinOp(">", Name(("chinSensor",)), Number(0.0)), Unary("!", Name(("pawRF",))))
    at = At(cond, Number(2000.0), DeviceSwitch(("motors",), "switch"), None)
    assert switch == Tagged("motorswitch", at)
    (edge,) = bodies(b"at (x > 1) hi: x onleave lo: x;")
    assert edge.onleave == Tagged("lo", ExprStatement(Name(("x",))))
    (track,) = bodies(b"w: whenever (ball) {t: 1},")
    body = Block(((Tagged("t", ExprStatement(Number(1.0))), ";"),))
    assert track == Tagged("w", Whenever(Name(("ball",)), None, body))
    (both,) = bodies(b"whenever (ball) {t: 1} else f: 0,")
    assert both == Whenever(Name(("ball",)), None, body, Tagged("f", ExprStatement(Number(0.0))))
    assert bodies(b"whenever (ball) t: 1;")[0].orelse is None
    assert bodies(b"onleave x;") == [Unsupported("onleave")]  # only after an at
    for text in (b"at x;", b"at (1) x onleave;", b"whenever (1 ~) x;", b"whenever (1) x else;"):
        (err,) = parse_script(text)
        assert isinstance(err, ScriptError), text


# Statements that differ only in their numbers share a template: pieces of text around number
# slots, spelled every way the lexer reads numbers, next to what could glue to them.
_AROUND = [
    "x", "x.", ".", "e", "E", "-", "- ", "+", " ", "(", ")", ", ", "[", "]", "legLF1", "s", "ms",
    "h", "a: ", "t << ", "=", " = ", " time:", "loop ", "{", "}", ";", "BIN ", '"', "/", "#",
    "\n", "<", "true", "++", "for (i = 0; i < ", "headPan.val", "robot.walk(", "emulator.frame(",
    "_", "9", "var ", "&", "|", "\x00", "*",
]
_NUMBERS = st.one_of(
    st.integers(0, 10**6).map(str),
    st.sampled_from(
        ["0", "00", "007", "12.", ".5", "1.5", "1e3", "1E-2", "2e+1", "2s", "500ms", "3m",
         "1h", "1e400", "0.0", "1.2.3", "5e", "9ms1"]
    ),
)
# ... and statements that parse, "{}" a number slot
_STATEMENTS = [
    "x = {} + {} * -{} ^ {} % {}",
    "drvR{}: emulator.frame({})",
    " t: f({}, -{}, - -{}, !{}, +{})",
    "loop {{a: b.val = {} time:{}s; wait({}) }}",
    "headPan.val = -{} speed:{}",
    "x: [{}, {}, legLF1.val, {}ms]",
    "for (i = {}; i < {}; i += {}) x = i",
    "if ({} <= {}) y = {} else y = -{}",
    "every ({}ms) noop",
    "x = true + {} - false",
    "a: b: c << {} | d & {}",
    "var x = {}",
]


def _slots(text: str) -> list[str | None]:
    pieces: list[str | None] = []
    for piece in text.split("{}"):
        pieces += [None, piece]
    return pieces[1:]


_SKELETONS = st.one_of(
    st.lists(st.one_of(st.sampled_from(_AROUND), st.none()), min_size=1, max_size=10),
    st.sampled_from(_STATEMENTS).map(_slots),
)


def _exactly(items: list) -> list:
    """outcome() in a form that also tells 0.0 from -0.0 and 1 from 1.0."""
    return [repr(x) for x in outcome(items)]


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(_SKELETONS, st.lists(st.lists(_NUMBERS, min_size=10, max_size=10), min_size=2, max_size=4))
def test_templates_give_what_parsing_gives(skeleton: list, fills: list[list[str]]) -> None:
    # None in the skeleton is a number slot; every fill spells the same statement's numbers
    # anew, so from the second on each may come from the first one's template.
    def statement(numbers: list[str]) -> bytes:
        it = iter(numbers)
        return ("".join(next(it) if p is None else p for p in skeleton) + ";").encode("latin-1")

    data = b"".join(statement(numbers) for numbers in fills)
    cached, uncached = _all(ScriptParser(), data), _all(_Uncached(), data)
    assert _exactly(cached) == _exactly(uncached)


@pytest.mark.parametrize(
    ("first", "second"),
    [
        (b"x = .5;", b"x = 5;"),  # the number's first character matters nowhere ...
        (b"x.5;", b"x5;"),  # ... but after an identifier: that was never a literal
        (b"x1.5;", b"x15;"),  # (nor after a digit)
        (b"f(5, 5);", b"f(\x00, 5);"),  # the template's mark in a text is no literal
        (b'x = "a" + 5 /* 6 */;', b'x = "a" + 7 /* 6 */;'),
        (b'x = "a 5" + 5;', b'x = "a 6" + 5;'),
        (b"x = 1.5;", b"x = 1.5.5;"),
        (b"x = -0;", b"x = -1;"),
        (b"x = - -1;", b"x = - -0;"),
        (b"x = 1e3;", b"x = 1e3e;"),
        (b"x = 1s;", b"x = 1ms;"),
        (b"x = 1;", b"x = 1 s;"),
        (b'x = "1";', b'x = "2";'),
        (b"drvR1: emulator.frame(12);", b"drvR2: emulator.frame(13.25);"),
        (b"a: b | c(1);", b"d: b | c(2);"),
        (b"T" * 64 + b": x = 1;", b"U" * 64 + b": x = 2;"),
        (b"T" * 64 + b": x = 1;", b"U" * 65 + b": x = 2;"),  # a tag too long is an error
        (b"for (i = 0; i < 10; i++) x = -i * 2s;", b"for (i = 5; i < 1e2; i++) x = -i * 3m;"),
    ],
)
def test_a_template_gives_exactly_a_fresh_parse(first: bytes, second: bytes) -> None:
    data = first + second + first
    assert _exactly(_all(ScriptParser(), data)) == _exactly(_all(_Uncached(), data))


def test_a_statement_that_differs_only_in_numbers_is_not_parsed_again(monkeypatch) -> None:
    parser = ScriptParser()
    _all(parser, b"drvR1: emulator.frame(1312);\nrobot.walkspeed = -2340;")

    def refuse(*args: object) -> None:
        raise AssertionError("parsed again")

    monkeypatch.setattr("protocols.urbi.script.parse_tokens", refuse)
    monkeypatch.setattr("protocols.urbi.script.tokenize", refuse)
    frame = ExprStatement(Call(("emulator", "frame"), (Number(77.0),)))
    assert _all(parser, b"drvR2: emulator.frame(77);\nrobot.walkspeed = -.5s;") == [
        Statement(Tagged("drvR2", frame), ";", 53),
        Statement(Assign(("robot", "walkspeed"), Number(-500.0)), ";", 79),
    ]

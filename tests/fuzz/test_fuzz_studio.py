"""The studio's refusals and their neighbours, sent over real HTTP to a real ``linkwright
studio``: random Host headers, Origins, content types, and things that are almost its
token, in its cookie, its header and its URL.

The property, for each request: the answer is the one the rule gives, read here
independently of the server's code (2xx for what may pass, a 403 for the rest), and never
a 5xx. Each test also checks that both answers came up among its examples. Headers are
sent byte for byte on a socket, with any character HTTP allows in a header (Latin-1 ones
too), so that the server, not a client library, meets them.
"""

from __future__ import annotations

import json
import re
import socket
import string
import urllib.parse
from collections.abc import Iterator

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.fuzz.conftest import EXAMPLES, budget
from tests.linkwright.studio import Studio, start_studio, stop_studio

pytestmark = pytest.mark.slow

LOOPBACK = ["127.0.0.1", "localhost", "[::1]"]
# What HTTP allows in a header's value (h11 takes these, as a browser or curl may send):
# visible ASCII, space and tab inside, and the Latin-1 characters above 0x7f.
HEADER_TEXT = st.text(
    st.sampled_from(string.printable[:95] + "\t" + "".join(map(chr, range(0x80, 0x100)))),
    max_size=40,
)
# A cookie's value as browsers send it: no quotes, commas, semicolons, spaces, backslashes.
COOKIE_TEXT = st.text(
    st.sampled_from([c for c in string.printable[:94] if c not in '"\\,; ']), max_size=40
)
# Media types near JSON and the ones a page elsewhere may send without asking; with
# whitespace that is not HTTP's (NBSP, NEL) around them.
MEDIA_TYPES = ["application/json", "APPLICATION/JSON", "text/plain", "multipart/form-data",
               "application/x-www-form-urlencoded", "application/json5", "application/jsonx",
               "json", "", "application/json\xa0", "\x85application/json"]  # fmt: skip
# Paths the server knows, and some it does not.
PATHS = ["/", "/api/session", "/api/worker", "/api/jobs/j1", "/files/run-5/a.txt", "/files/nope",
         "/static/studio.js", "/static/nope", "/nope", "/api/examples/garbage-truck",
         "/favicon.ico"]  # fmt: skip
BODY = json.dumps({"design": json.loads((EXAMPLES / "garbage-truck" / "design.json").read_text())})


@pytest.fixture(scope="module")
def studio(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Studio]:
    running = start_studio(tmp_path_factory.mktemp("fuzz-studio") / "workspace")
    yield running
    status, err = stop_studio(running)
    assert status == 130 and "Traceback" not in err, err


def request(studio: Studio, method: str, target: str, headers: list[tuple[str, str]],
            body: str = "") -> int:  # fmt: skip
    """The status of one request, its head sent byte for byte as given (Latin-1)."""
    head = [f"{method} {target} HTTP/1.1", *(f"{name}: {value}" for name, value in headers)]
    head += ["Connection: close", f"Content-Length: {len(body.encode())}"]
    with socket.create_connection(("127.0.0.1", studio.port), timeout=60) as sock:
        sock.sendall(("\r\n".join(head) + "\r\n\r\n").encode("latin-1") + body.encode())
        answer = b""
        while chunk := sock.recv(65536):
            answer += chunk
    status = int(answer.split(b" ", 2)[1])
    assert status < 500, answer[:600]
    return status


def host(studio: Studio) -> tuple[str, str]:
    return "Host", f"127.0.0.1:{studio.port}"


def cookie(studio: Studio) -> tuple[str, str]:
    return "Cookie", studio.cookie


def loopback_name() -> st.SearchStrategy[str]:
    """A loopback name in any letter case."""
    return st.sampled_from(LOOPBACK).flatmap(
        lambda name: st.lists(st.booleans(), min_size=len(name), max_size=len(name)).map(
            lambda upper: "".join(c.upper() if u else c for c, u in zip(name, upper, strict=True))
        )
    )


def authority(port: int) -> st.SearchStrategy[str]:
    """Names and ports near the studio's own, and anything else."""
    ports = st.one_of(
        st.just(str(port)),
        st.integers(0, 70000).map(str),
        st.sampled_from([f"0{port}", f"{port}.", f"{port} ", f"+{port}", ""]),
        HEADER_TEXT,
    )
    names = st.one_of(
        loopback_name(),
        loopback_name().map(lambda n: f"{n}.evil.example"),
        st.sampled_from(["evil.example", "127.0.0.2", "127.1", "0.0.0.0", "::1", "[::1", ""]),
        HEADER_TEXT,
    )
    return st.one_of(
        st.tuples(names, ports).map(lambda np: f"{np[0]}:{np[1]}"),
        names,
        HEADER_TEXT,
    )


def ows(text: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    """``text`` with HTTP's optional whitespace around it, which the server must ignore."""
    pad = st.sampled_from(["", " ", "\t", "  "])
    return st.tuples(pad, text, pad).map("".join)


def _our_authority(value: str, port: int) -> bool:
    return re.fullmatch(rf"(127\.0\.0\.1|localhost|\[::1\]):{port}", value, re.I) is not None


def both_seen(seen: set[bool]) -> None:
    """Both answers came up among a test's examples (else it tested one side only)."""
    assert seen == {True, False}, f"only {seen} among the examples: the strategy is too narrow"


def test_only_the_loopback_with_its_port_is_a_host(studio: Studio) -> None:
    seen: set[bool] = set()

    @settings(max_examples=budget(80))
    @given(data=st.data())
    def check(data: st.DataObject) -> None:
        value = data.draw(ows(authority(studio.port)), "Host")
        passes = _our_authority(value.strip(" \t"), studio.port)
        status = request(studio, "GET", "/api/worker", [("Host", value), cookie(studio)])
        assert status == (200 if passes else 403), (value, status)
        seen.add(passes)

    check()
    both_seen(seen)


def test_only_the_studios_own_origin_may_change_anything(studio: Studio) -> None:
    seen: set[bool] = set()

    @settings(max_examples=budget(80))
    @given(data=st.data())
    def check(data: st.DataObject) -> None:
        scheme = data.draw(st.sampled_from(["http://", "HTTP://", "https://", "ws://", ""]))
        origin = data.draw(
            st.one_of(
                st.none(),
                st.just("null"),
                ows(authority(studio.port).map(lambda a: scheme + a)),
                HEADER_TEXT,
            ),
            "Origin",
        )
        headers = [host(studio), cookie(studio), ("Content-Type", "application/json")]
        if origin is not None:
            headers.append(("Origin", origin))
        stripped = None if origin is None else origin.strip(" \t")
        passes = stripped is None or (
            stripped[:7].lower() == "http://" and _our_authority(stripped[7:], studio.port)
        )
        status = request(studio, "POST", "/api/design/check", headers, BODY)
        assert status == (200 if passes else 403), (origin, status)
        seen.add(passes)

    check()
    both_seen(seen)


def test_a_body_is_read_only_as_json(studio: Studio) -> None:
    media = st.sampled_from(MEDIA_TYPES)
    params = st.sampled_from(["", "; charset=utf-8", ";", "; boundary=x", ",text/plain"])

    seen: set[bool] = set()

    @settings(max_examples=budget(80))
    @given(data=st.data())
    def check(data: st.DataObject) -> None:
        kind = data.draw(
            st.one_of(st.none(), ows(st.tuples(media, params).map("".join)), HEADER_TEXT),
            "Content-Type",
        )
        headers = [host(studio), cookie(studio)]
        if kind is not None:
            headers.append(("Content-Type", kind))
        # The media type is what comes before any ';', without HTTP's whitespace.
        passes = kind is not None and kind.split(";")[0].strip(" \t").lower() == "application/json"
        status = request(studio, "POST", "/api/design/check", headers, BODY)
        assert status == (200 if passes else 403), (kind, status)
        seen.add(passes)

    check()
    both_seen(seen)


def almost(token: str, text: st.SearchStrategy[str]) -> st.SearchStrategy[str]:
    """The token, and things near it: a prefix (the empty one too), text added before or
    after, letters' case changed, or other text."""
    swap = st.sets(st.integers(0, len(token) - 1), min_size=1).map(
        lambda at: "".join(c.swapcase() if i in at else c for i, c in enumerate(token))
    )
    return st.one_of(
        st.just(token),
        st.integers(0, len(token) - 1).map(lambda k: token[:k]),
        text.filter(bool).map(lambda s: token + s),
        text.filter(bool).map(lambda s: s + token),
        swap,
        text,
    )


def test_only_the_token_opens_it_by_cookie_header_or_url(studio: Studio) -> None:
    name = f"linkwright-studio-{studio.port}"

    seen: set[bool] = set()

    @settings(max_examples=budget(120))
    @given(data=st.data())
    def check(data: st.DataObject) -> None:
        carrier = data.draw(st.sampled_from(["cookie", "header", "url"]), "carrier")
        if carrier == "cookie":
            given = data.draw(almost(studio.token, COOKIE_TEXT), "cookie")
            other = data.draw(st.sampled_from(["", "theme=dark; ", f"{name}x=1; "]))
            cookie_name = data.draw(st.sampled_from([name, name.upper(), "token", f"{name}0"]))
            headers = [host(studio), ("Cookie", f"{other}{cookie_name}={given}")]
            passes = cookie_name == name and given == studio.token
            status = request(studio, "GET", "/api/worker", headers)
            assert status == (200 if passes else 403), (headers, status)
        elif carrier == "header":
            given = data.draw(ows(almost(studio.token, HEADER_TEXT)), "credentials")
            scheme = data.draw(st.sampled_from(["token", "Token", "TOKEN", "Bearer", "tok", ""]))
            value = data.draw(ows(st.just(f"{scheme} {given}")), "Authorization")
            passes = scheme.lower() == "token" and given.strip(" \t") == studio.token
            status = request(studio, "GET", "/api/worker", [host(studio), ("Authorization", value)])
            assert status == (200 if passes else 403), (value, status)
        else:
            given = data.draw(almost(studio.token, HEADER_TEXT), "?token=")
            target = "/?token=" + urllib.parse.quote(given, safe="")
            passes = given == studio.token
            status = request(studio, "GET", target, [host(studio)])
            assert status == (303 if passes else 403), (target, status)
        seen.add(passes)

    check()
    both_seen(seen)


def test_the_page_and_the_files_need_the_token_too(studio: Studio) -> None:
    """Any path the server knows, or not: without the token a 403 (never a 404 that would
    say what exists), with it what the path is."""
    (studio.workspace / "run-5").mkdir(exist_ok=True)
    (studio.workspace / "run-5" / "a.txt").write_text("yours")
    paths = st.one_of(
        st.sampled_from(PATHS),
        st.text(st.sampled_from(string.ascii_letters + string.digits + "/._-%"), max_size=30).map(
            lambda p: "/" + p
        ),
    )

    seen: set[bool] = set()

    @settings(max_examples=budget(80))
    @given(path=paths, authorized=st.booleans())
    def check(path: str, authorized: bool) -> None:
        headers = [host(studio), *([cookie(studio)] if authorized else [])]
        status = request(studio, "GET", path, headers)
        if authorized:
            assert status != 403, (path, status)
        else:
            assert status == 403, (path, status)
        seen.add(authorized)

    check()
    both_seen(seen)

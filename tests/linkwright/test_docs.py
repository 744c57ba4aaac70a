"""The README and docs/ as a forge shows them: every relative link and picture resolves to a
file of the repository (and its #anchor to a heading there), nothing points outside the
repository or cites an internal issue number, and the README stays a front page that opens
with the two set-up commands."""

from __future__ import annotations

import os
import re
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parents[2]
README_MAX_LINES = 300
# The README's first lines, exactly: the two commands a new user runs.
README_OPENING = """# linkwright

```sh
make demo    # set-up on first use (.venv), then the whole pipeline on a bundled example
make test    # lint (ruff), types (mypy) and every test (pytest)
```
"""

_FENCE = re.compile(r"^ {0,3}(```|~~~).*?^ {0,3}\1[^\n]*$", re.MULTILINE | re.DOTALL)
_CODE_SPAN = re.compile(r"(`+)(?:(?!\1).)+?\1", re.DOTALL)
# [text](target "title") and ![alt](target), the text holding at most one level of brackets.
_INLINE_LINK = re.compile(
    r"!?\[(?:[^\[\]]|\[[^\[\]]*\])*\]\(\s*<?([^)\s>]*)>?(?:\s+\"[^\"]*\")?\s*\)"
)
_REFERENCE_LINK = re.compile(r"^ {0,3}\[[^\]]+\]:\s*<?(\S+?)>?(?:\s+\"[^\"]*\")?\s*$", re.MULTILINE)
_HTML_LINK = re.compile(r"<(?:a|img)\s[^>]*?(?:href|src)=\"([^\"]*)\"", re.IGNORECASE)
_HEADING = re.compile(r"^ {0,3}(#{1,6})\s+(.*?)\s*#*\s*$", re.MULTILINE)
_SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")
_BARE_URL = re.compile(r"\b(?:https?|ftp)://(?!(?:127\.0\.0\.1|localhost)\b)[^\s)>\]]+")
_ISSUE = re.compile(r"\bissues?\s+#?\d+", re.IGNORECASE)


def doc_files(root: Path) -> list[Path]:
    """README.md, every Markdown file under docs/, and the bundled examples' README (the
    README links it; it ships in the package)."""
    examples = root / "linkwright" / "examples" / "README.md"
    return [
        root / "README.md",
        *sorted((root / "docs").rglob("*.md")),
        *([examples] if examples.is_file() else []),
    ]


def _prose(text: str) -> str:
    """``text`` without its code: fenced blocks and code spans (their links are commands)."""
    return _CODE_SPAN.sub("", _FENCE.sub("", text))


def github_slug(heading: str) -> str:
    """The anchor GitHub gives a heading: its text (links reduced to their words) lower-cased,
    punctuation dropped but for ``-`` and ``_``, each space a ``-``."""
    text = re.sub(r"!?\[([^\]]*)\]\([^)]*\)", r"\1", heading)
    text = re.sub(r"<[^>]+>", "", text).lower()
    text = "".join(c for c in text if c.isalnum() or c in " -_")
    return text.replace(" ", "-")


def anchors(text: str) -> set[str]:
    """Every heading's slug in a Markdown text, a repeated one numbered as GitHub does."""
    seen: dict[str, int] = {}
    out = set()
    for match in _HEADING.finditer(_FENCE.sub("", text)):
        slug = github_slug(match.group(2))
        count = seen.get(slug, 0)
        seen[slug] = count + 1
        out.add(slug if count == 0 else f"{slug}-{count}")
    return out


def links(text: str) -> list[str]:
    """The targets of a Markdown text's links and pictures, code left out."""
    prose = _prose(text)
    return [
        m.group(1)
        for pattern in (_INLINE_LINK, _REFERENCE_LINK, _HTML_LINK)
        for m in pattern.finditer(prose)
    ]


def _through_symlink(root: Path, relative: Path) -> Path | None:
    """The first folder or file of ``relative`` (under ``root``) that is a symbolic link: a
    forge shows a link as a small file, not as what it points to."""
    here = root
    for part in relative.parts:
        here = here / part
        if here.is_symlink():
            return here.relative_to(root)
    return None


def check_link(root: Path, source: Path, target: str, slugs: dict[Path, set[str]]) -> str | None:
    """What is wrong with the link ``target`` in file ``source``, or None."""
    if not target:
        return "an empty link"
    if _SCHEME.match(target) or target.startswith("//"):
        return f"{target}: points outside the repository"
    if "../shared" in target:
        return f"{target}: points outside the repository (../shared)"
    if target.startswith("/"):
        return f"{target}: an absolute path; write it relative to {source.name}"
    path_part, _, anchor = target.partition("#")
    if path_part:
        joined = os.path.normpath(source.parent / unquote(path_part))
        relative = Path(os.path.relpath(joined, root))
        if relative.parts and relative.parts[0] == os.pardir:
            return f"{target}: leaves the repository"
        if not (root / relative).exists():
            return f"{target}: no such file in the repository ({relative})"
        link = _through_symlink(root, relative)
        if link is not None:
            real = Path(os.path.relpath(os.path.realpath(root / link), root))
            return f"{target}: goes through the symbolic link {link}; link to {real} instead"
        destination = root / relative
    else:
        destination = source
    if anchor and destination.suffix == ".md":
        if destination not in slugs:
            slugs[destination] = anchors(destination.read_text(encoding="utf-8"))
        if anchor not in slugs[destination]:
            return f"{target}: no heading with the anchor #{anchor} in {destination.name}"
    return None


def check_docs(root: Path, files: list[Path]) -> list[str]:
    """Every problem in ``files`` (Markdown under ``root``), one line each, as ``file:
    problem``: broken or outside links, ``../shared``, bare outside URLs, issue numbers."""
    problems = []
    slugs: dict[Path, set[str]] = {}
    for source in files:
        text = source.read_text(encoding="utf-8")
        name = source.relative_to(root)
        for target in links(text):
            problem = check_link(root, source, target, slugs)
            if problem:
                problems.append(f"{name}: {problem}")
        for number, line in enumerate(text.splitlines(), 1):
            if "../shared" in line:
                problems.append(f"{name}:{number}: refers to ../shared, outside the repository")
            elif "DESIGN.md" in line and not (root / "DESIGN.md").is_file():
                problems.append(
                    f"{name}:{number}: refers to DESIGN.md, not in the repository "
                    "(the formats are in docs/formats.md)"
                )
            for issue in _ISSUE.finditer(line):
                problems.append(f"{name}:{number}: cites an internal issue ({issue.group(0)!r})")
        for url in _BARE_URL.finditer(_INLINE_LINK.sub("", _prose(text))):
            problems.append(f"{name}: {url.group(0)}: points outside the repository")
    return problems


def unreachable(root: Path, files: list[Path]) -> list[Path]:
    """The docs pages that no chain of links from the README reaches."""
    start = root / "README.md"
    seen, todo = {start}, [start]
    while todo:
        page = todo.pop()
        for target in links(page.read_text(encoding="utf-8")):
            path_part = target.partition("#")[0]
            if not path_part or _SCHEME.match(path_part):
                continue
            found = Path(os.path.normpath(page.parent / unquote(path_part)))
            if found.suffix == ".md" and found.is_file() and found not in seen:
                seen.add(found)
                todo.append(found)
    return [f for f in files if f not in seen]


# The repository's own docs ---------------------------------------------------------------


def test_every_link_resolves_and_nothing_points_outside() -> None:
    problems = check_docs(ROOT, doc_files(ROOT))
    assert not problems, "\n".join(problems)


def test_every_docs_page_is_reached_from_the_readme() -> None:
    lost = unreachable(ROOT, doc_files(ROOT))
    assert not lost, f"linked from nowhere: {[str(p.relative_to(ROOT)) for p in lost]}"


def test_the_readme_is_a_front_page() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert text.startswith(README_OPENING), "README.md must open with `make demo` and `make test`"
    lines = text.count("\n")
    assert lines <= README_MAX_LINES, f"README.md has {lines} lines, more than {README_MAX_LINES}"
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    for target in ("demo:", "test:"):
        assert re.search(rf"^{target}", makefile, re.MULTILINE), f"the Makefile lost {target}"


def test_the_readme_lists_every_command_with_its_guide() -> None:
    """Each command of ``linkwright --help`` has its line in the README's table, with a link
    into docs/guide/."""
    from linkwright.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    commands = sorted(sub.choices or ())
    rows = {
        m.group(1): m.group(0)
        for m in re.finditer(r"^\| `([a-z-]+)[^`]*` \|.*$", (ROOT / "README.md").read_text(), re.M)
    }
    missing = [c for c in commands if c not in rows]
    assert not missing, f"commands without a line in the README: {missing}"
    unguided = [c for c in commands if "](docs/guide/" not in rows[c]]
    assert not unguided, f"commands whose line links no guide: {unguided}"


# The checker itself, on a small repository with one of each fault -----------------------


def _sample(tmp_path: Path, readme: str, extra: dict[str, str] | None = None) -> Path:
    (tmp_path / "docs" / "guide").mkdir(parents=True)
    (tmp_path / "docs" / "guide" / "page.md").write_text(
        "# A page\n\n## `linkwright demo [-o DIR]`: the demo\n\n## Same\n\n## Same\n"
    )
    (tmp_path / "docs" / "shot.png").write_bytes(b"\x89PNG")
    (tmp_path / "real").mkdir()
    (tmp_path / "real" / "README.md").write_text("# Real\n")
    (tmp_path / "alias").symlink_to("real")
    for name, text in (extra or {}).items():
        (tmp_path / name).write_text(text)
    (tmp_path / "README.md").write_text(readme)
    return tmp_path


def test_the_checker_passes_good_links(tmp_path: Path) -> None:
    root = _sample(
        tmp_path,
        "# Top\n\n[page](docs/guide/page.md),"
        " [demo](docs/guide/page.md#linkwright-demo--o-dir-the-demo),"
        " [second](docs/guide/page.md#same-1), [up](#top), ![shot](docs/shot.png 'a shot'),"
        " [real](real/README.md)\n\n"
        "```sh\nlinkwright path ../elsewhere/x.json  # [x](nowhere)\n```\n"
        "Open `http://127.0.0.1:8000/` or http://localhost:8000/.\n",
    )
    assert check_docs(root, doc_files(root)) == []
    assert unreachable(root, doc_files(root)) == []


@pytest.mark.parametrize(
    ("line", "expected"),
    [
        ("[gone](docs/guide/missing.md)", "no such file"),
        ("![gone](docs/missing.png)", "no such file"),
        ("[bad anchor](docs/guide/page.md#nowhere)", "no heading with the anchor #nowhere"),
        ("[here](#nowhere)", "no heading with the anchor #nowhere"),
        ("[third](docs/guide/page.md#same-2)", "no heading with the anchor #same-2"),
        ("[design](../shared/DESIGN.md)", "outside the repository"),
        ("the format is in `../shared/DESIGN.md`", "refers to ../shared"),
        ("a `curve.json` object (DESIGN.md)", "refers to DESIGN.md"),
        ("[out](../../etc/passwd)", "leaves the repository"),
        ("[web](https://example.com/linkwright)", "points outside the repository"),
        ("see https://example.com/paper.pdf", "points outside the repository"),
        ("[abs](/docs/guide/page.md)", "an absolute path"),
        ("[alias](alias/README.md)", "goes through the symbolic link alias; link to real"),
        ("as issue 8 found", "cites an internal issue"),
        ("(Issue #12, item 3)", "cites an internal issue"),
    ],
)
def test_the_checker_catches(tmp_path: Path, line: str, expected: str) -> None:
    root = _sample(tmp_path, f"# Top\n\n[page](docs/guide/page.md)\n\n{line}\n")
    problems = check_docs(root, doc_files(root))
    assert any(expected in p for p in problems), problems


def test_the_checker_finds_a_page_linked_from_nowhere(tmp_path: Path) -> None:
    root = _sample(tmp_path, "# Top\n")
    assert unreachable(root, doc_files(root)) == [root / "docs" / "guide" / "page.md"]


@pytest.mark.parametrize(
    ("heading", "slug"),
    [
        (
            "`linkwright simulate DESIGN.json LINKAGE.json -o OUT`",
            "linkwright-simulate-designjson-linkagejson--o-out",
        ),
        (
            "Task constraints: a gripper's jaw (`task` in `curve.json`)",
            "task-constraints-a-grippers-jaw-task-in-curvejson",
        ),
        ("User's guide, by command", "users-guide-by-command"),
        ("How it works: [the papers](x.md)", "how-it-works-the-papers"),
    ],
)
def test_github_slug(heading: str, slug: str) -> None:
    assert github_slug(heading) == slug

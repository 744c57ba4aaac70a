"""Writing output files whole or not at all.

Each file goes to a temporary name in its own folder and is renamed into
place, so a crash or a full disk never leaves a half-written file behind. A
stage's outputs (`write_stage`) are all written before the first is moved into
the output folder, and only the names the stage owns are replaced there: the
user's files and other stages' stay.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import math
import os
import secrets
import shutil
import sys
import tempfile
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from contextvars import ContextVar
from pathlib import Path
from typing import Any

from linkwright.synthesis.errors import InputError


def write_bytes_atomic(data: bytes, path: str | os.PathLike[str]) -> None:
    """Write ``data`` to ``path`` atomically, creating its folder if needed. A ``path``
    that exists as anything but a regular file (a device such as /dev/null, a folder, a
    pipe) is bad input: the rename would replace it; so is a symbolic link, whose target
    a write through it would change and whose rename would replace the user's link."""
    path = Path(path)
    if path.is_symlink():
        raise InputError(
            str(path), None, "is a symbolic link; refusing to replace it or write through it"
        )
    if path.exists() and not path.is_file():
        raise InputError(str(path), None, "is not a regular file; refusing to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    # Not mkstemp: its files are private (0600); this one gets the umask's permissions.
    tmp = path.parent / f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp"
    unsynced = _UNSYNCED.get()
    try:
        with tmp.open("xb") as f:
            f.write(data)
            if unsynced is None:
                f.flush()
                os.fsync(f.fileno())
        tmp.replace(path)
        if unsynced is not None:
            unsynced.append(path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


# Inside `write_stage`: the files written into its private folder, each put on disk
# (fsync) by the stage before any is moved into the output folder, all at once: one at a
# time, as each file is written, the disk's waits added up (3-4 ms a file, a synth writes
# seven). None elsewhere: each file is put on disk as it is written.
_UNSYNCED: ContextVar[list[Path] | None] = ContextVar("unsynced", default=None)


def _sync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _sync_all(paths: Sequence[Path]) -> None:
    """Put every file of ``paths`` on disk, the waits for the disk overlapping (fsync lets
    the other threads run)."""
    if len(paths) < 2:
        for path in paths:
            _sync(path)
        return
    from concurrent.futures import ThreadPoolExecutor  # logging with it: not for --help

    with ThreadPoolExecutor(max_workers=min(8, len(paths))) as pool:
        list(pool.map(_sync, paths))


def write_text_atomic(text: str, path: str | os.PathLike[str]) -> None:
    write_bytes_atomic(text.encode("utf-8"), path)


def finite_json(value: Any) -> Any:
    """``value`` with every inf and NaN (which JSON has not) made None, through dicts and
    lists: for records whose figures may be unbounded (a Q of no four-bar)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: finite_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [finite_json(v) for v in value]
    return value


def write_json_atomic(data: object, path: str | os.PathLike[str], indent: int | None = 2) -> None:
    """Write ``data`` as JSON (NaN refused: it is not JSON), atomically: indented by
    ``indent`` spaces, or on one line with None (json's C encoder; indenting takes its
    Python one, about 4x slower)."""
    write_text_atomic(json.dumps(data, indent=indent, allow_nan=False) + "\n", path)


def check_output_folder(out: str | os.PathLike[str], option: str = "-o") -> None:
    """Refuse an output folder that is a file, or the working folder or one of its
    parents (a stage writes its files into ``out``, beside whatever else is there)."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(option, None, f"{str(out)!r} is a file, not a folder")
    resolved, here = out.resolve(), Path.cwd().resolve()
    if here == resolved or here.is_relative_to(resolved):
        raise InputError(
            option,
            None,
            f"{str(out)!r} is the working folder or one of its parents; name a folder for "
            "this run's files",
        )


# Folders this process holds (`folder_lock`): resolved path -> [fd, depth].
_HELD: dict[Path, list[int]] = {}


@contextmanager
def folder_lock(folder: str | os.PathLike[str]) -> Iterator[None]:
    """Hold ``folder`` for this command: another linkwright command that reads or writes it
    meanwhile stops with exit 2 instead of mixing its files with this one's (a verify of
    the old linkage landing beside a new one). The lock is the folder's own (flock on the
    directory: no lock file), released when the process ends however it ends; taken again
    by this process it nests. A folder that does not exist yet is not locked."""
    folder = Path(folder)
    key = folder.resolve()
    if key in _HELD:
        _HELD[key][1] += 1
        try:
            yield
        finally:
            _HELD[key][1] -= 1
        return
    if not folder.is_dir():
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise InputError(
            str(folder),
            None,
            "another linkwright command is using this folder; run this one when it has finished",
        ) from None
    _HELD[key] = [fd, 1]
    try:
        yield
    finally:
        del _HELD[key]
        os.close(fd)  # releases the flock


def write_stage(
    out: Path,
    files: Mapping[str, Callable[[Path], None]] | Sequence[str],
    write: Callable[[Path], None] | None = None,
) -> list[str]:
    """Write a stage's outputs into ``out``: all of them, or none; returns the names
    written (a folder's with a trailing ``/``), in the stage's order, for its "wrote" line.

    Either ``files`` maps each top-level name the stage owns in ``out`` (a file, or a
    folder like ``parts``) to a function writing it at the path given; or ``files`` lists
    the names and ``write(folder)`` writes them into ``folder``. Everything is written into
    a temporary folder inside ``out`` first; only then is each name moved into place,
    replacing the earlier run's, and an owned name this run did not write is removed (an
    earlier run's stale file). Names the stage does not own are never touched. An owned
    folder (``parts``) is merged, not replaced: its files from this run replace theirs, the
    files the stage wrote there before and not now are removed (the folder's `MANIFEST`
    lists them), and any other file in it (the user's own) stays.
    """
    owned = list(files)
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        with folder_lock(out):
            return _write_stage(out, owned, files, write)
    except OSError as exc:
        # A parent that is a file, a read-only folder, /proc, a full disk: the place is at
        # fault, not the work, and nothing of this run was left there.
        raise InputError(str(out), None, f"cannot write there: {exc.strerror or exc}") from exc


def _write_stage(
    out: Path,
    owned: list[str],
    files: Mapping[str, Callable[[Path], None]] | Sequence[str],
    write: Callable[[Path], None] | None,
) -> list[str]:
    tmp = Path(tempfile.mkdtemp(prefix=".linkwright-", dir=out))
    unsynced: list[Path] = []
    collecting = _UNSYNCED.set(unsynced)
    try:
        try:
            if write is None:
                assert isinstance(files, Mapping)
                for name, writer in files.items():
                    writer(tmp / name)
            else:
                write(tmp)
        finally:
            _UNSYNCED.reset(collecting)
        _sync_all(unsynced)
        written = [n + "/" if (tmp / n).is_dir() else n for n in owned if (tmp / n).exists()]
        trash = tmp / ".old"
        trash.mkdir()
        for name in owned:
            target, new = out / name, tmp / name
            if target.is_dir() and not target.is_symlink() and (new.is_dir() or not new.exists()):
                _merge_folder(target, new if new.exists() else None)
                continue
            if target.is_dir() and not target.is_symlink():
                target.rename(trash / name)
            if new.is_dir():
                _write_manifest(new, _files_under(new))
            if new.exists():
                new.replace(target)
            elif target.exists() or target.is_symlink():
                target.unlink()
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return written


def wrote_line(out: str | os.PathLike[str], names: Sequence[str]) -> str:
    """A stage's last line: ``wrote OUT/: a.json, b.svg, parts/``."""
    return f"wrote {Path(out)}/: {', '.join(names)}"


# In an owned folder (``parts/``): the files the stage wrote there, one relative path a line.
MANIFEST = ".linkwright-files"


def _files_under(folder: Path) -> list[str]:
    return sorted(
        p.relative_to(folder).as_posix()
        for p in folder.rglob("*")
        if p.is_file() and p.name != MANIFEST
    )


def _write_manifest(folder: Path, names: list[str]) -> None:
    write_text_atomic("".join(f"{n}\n" for n in names), folder / MANIFEST)


def _merge_folder(target: Path, new: Path | None) -> None:
    """Move ``new``'s files into the existing folder ``target`` (each replaced whole), and
    remove those of target's manifest that ``new`` does not hold; nothing else of target is
    touched. ``new`` None: the stage wrote no such folder this time."""
    manifest = target / MANIFEST
    before = manifest.read_text().split("\n") if manifest.is_file() else []
    now = []
    if new is not None:
        now = _files_under(new)
        for name in now:
            (target / name).parent.mkdir(parents=True, exist_ok=True)
            (new / name).replace(target / name)
    for name in set(before) - set(now) - {""}:
        stale = target / name
        if ".." not in Path(name).parts and stale.is_file() and not stale.is_symlink():
            stale.unlink()
    if now:
        _write_manifest(target, now)
    else:
        manifest.unlink(missing_ok=True)
        with contextlib.suppress(OSError):
            target.rmdir()  # only if nothing else (the user's) is left in it


# Every file linkwright reads is far smaller: a 10,000-point polygon is about 0.4 MB.
MAX_FILE_BYTES = 64 * 1024 * 1024


def read_json(path: str | os.PathLike[str], error: type[InputError]) -> object:
    """Read and decode a JSON file people may have edited; every failure is ``error``.

    ``error(source, None, message)`` says why: the file cannot be read, is not UTF-8 text
    (a byte-order mark is fine: some editors write one), is not JSON (with the line and
    column), repeats a key within an object (JSON allows it, but the second value would
    silently win), nests too deeply, holds an integer of more than 4300 digits, or is
    larger than `MAX_FILE_BYTES`.
    """
    source = str(path)
    try:
        size = Path(path).stat().st_size
        if size > MAX_FILE_BYTES:
            raise error(
                source, None, f"{size} bytes is more than the {MAX_FILE_BYTES} a file may have"
            )
        text = Path(path).read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise error(source, None, f"cannot read the file: {exc.strerror or exc}") from exc
    except UnicodeDecodeError as exc:
        raise error(
            source, None, f"not UTF-8 text (byte {exc.start}): save it as UTF-8 JSON"
        ) from exc
    try:
        return json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as exc:
        message = f"not valid JSON: {exc.msg} at line {exc.lineno}, column {exc.colno}"
        raise error(source, None, message) from exc
    except _DuplicateKeyError as exc:
        message = f"not valid JSON here: key {exc.key!r} appears twice in an object"
        raise error(source, None, message) from exc
    except RecursionError as exc:
        raise error(source, None, "not valid JSON: nested too deeply") from exc
    except ValueError as exc:  # what else json raises: Python's int-to-string limit
        limit = sys.get_int_max_str_digits()
        message = f"not valid JSON here: an integer of more than {limit} digits"
        raise error(source, None, message) from exc


class _DuplicateKeyError(ValueError):
    def __init__(self, key: str) -> None:
        super().__init__(key)
        self.key = key


def _no_duplicate_keys(pairs: list[tuple[str, object]]) -> dict[str, object]:
    result: dict[str, object] = {}
    for key, value in pairs:
        if key in result:
            raise _DuplicateKeyError(key)
        result[key] = value
    return result

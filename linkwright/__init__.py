"""The linkwright command line and the pipeline that chains the stages."""

from __future__ import annotations

from typing import Any

__version__: str  # the one in pyproject.toml, as installed; "0+unknown" in a bare checkout


def __getattr__(name: str) -> Any:
    # Read from the installed metadata on first use: importlib.metadata costs ~50 ms, and
    # `linkwright --help` has no use for it.
    if name != "__version__":
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from importlib.metadata import PackageNotFoundError, version

    try:
        value = version("linkwright")
    except PackageNotFoundError:  # a checkout on the path, not installed
        value = "0+unknown"
    globals()["__version__"] = value
    return value

"""The linkwright command line and the pipeline that chains the stages."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("linkwright")  # the one in pyproject.toml, as installed
except PackageNotFoundError:  # a checkout on the path, not installed
    __version__ = "0+unknown"

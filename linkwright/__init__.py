"""The linkwright command line and the pipeline that chains the stages."""

# The distribution's one version: pyproject.toml reads it from here (setuptools' dynamic
# version). A constant rather than importlib.metadata's lookup, which imports email, csv
# and zipfile: 30-80 ms of every synth, whose record carries the version.
__version__ = "0.1.0"

"""``python -m linkwright``: the same as the ``linkwright`` command."""

from linkwright.cli import run

run()

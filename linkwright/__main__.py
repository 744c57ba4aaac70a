"""``python -m linkwright``: the same as the ``linkwright`` command."""

from linkwright.entry import run

run()

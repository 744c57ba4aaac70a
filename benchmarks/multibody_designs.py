"""The multi-body tools' files against the two-body tool: `original_designs.py`'s ``multi``
group, kept under its old name.

    .venv/bin/python benchmarks/multibody_designs.py [--seeds 0 1 2] [--designs NAME ...]
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.original_designs import main

if __name__ == "__main__":
    main(["--groups", "multi", *sys.argv[1:]])

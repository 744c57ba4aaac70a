"""The choices of a path synthesis, as the command line and the studio name them.

Nothing imported, so that ``linkwright path --help`` costs no SciPy or SCIP; `portfolio`
re-exports both.
"""

from __future__ import annotations

METHODS = ("auto", "global", "local", "ga")
# Where the coupler point may be: on the line C-D (the paper's model), anywhere on the
# coupler, or both tried and the better kept.
COUPLERS = ("collinear", "general", "auto")

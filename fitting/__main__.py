"""Command line: `python -m fitting COMMAND` (also installed as `opifex-fit COMMAND`).

The parser and the commands live in `fitting._cli` (`demo`, `fit-shape`, `relax`, `train`);
run `python -m fitting --help` for the list and `python -m fitting COMMAND --help` for each.
"""

from __future__ import annotations

import sys

from ._cli import main as main

if __name__ == "__main__":
    sys.exit(main())

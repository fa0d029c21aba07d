"""`python -m phongfit`: the `phongfit` command."""

import sys

from ._cli import main

sys.exit(main())

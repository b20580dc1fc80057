"""``python -m vtcsuite``: the command line."""

import sys

from vtcsuite.cli import main

sys.exit(main())

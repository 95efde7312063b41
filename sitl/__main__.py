"""`python -m sitl MISSION ...` is `usv-companion sitl MISSION ...`."""

import sys

from sitl.cli import run

sys.exit(run())

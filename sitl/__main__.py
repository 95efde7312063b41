"""`python -m sitl MISSION ...` is `usv-companion sitl MISSION ...`."""

import sys

from usv_companion.cli import main

sys.exit(main(["sitl", *sys.argv[1:]]))

"""`python -m usv_companion` is the `usv-companion` command."""

import sys

from usv_companion.cli import main

sys.exit(main())

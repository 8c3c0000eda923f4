"""``python -m combrl``: the same command line as ``combrl``."""

import sys

from combrl.cli import main

sys.exit(main())

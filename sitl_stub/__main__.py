"""``python -m sitl_stub``."""

import sys

from .cli import main

sys.exit(main())

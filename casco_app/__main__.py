"""``python -m casco_app``: the ``casco-robot`` command (for an interpreter whose scripts are not on PATH)."""

import sys

from casco_app.cli import main

sys.exit(main())

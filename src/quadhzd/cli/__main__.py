"""``python -m quadhzd.cli``: the same program as the ``quadhzd`` command."""

import sys

from .app import main

sys.exit(main())

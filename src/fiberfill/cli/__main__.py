"""``python -m fiberfill.cli``: the ``fiberfill`` command."""

import sys

from . import main

sys.exit(main())

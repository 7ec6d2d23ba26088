"""``python -m tavi ARGS``: the same as the ``tavi`` command."""

import sys

from .cli import main

sys.exit(main())

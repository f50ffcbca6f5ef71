"""``python -m tpqp`` is the ``tpqp`` command."""

import sys

from .cli import main

sys.exit(main())

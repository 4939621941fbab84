"""``python -m mocap2usd`` is the ``mocap2usd`` command."""

import sys

from .cli import main

sys.exit(main())

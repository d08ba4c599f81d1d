"""``python -m gpom.cli``: the ``gpom`` command."""

import sys

from gpom.cli import main

sys.exit(main())

"""``python -m tools.cli``: the ``navhil`` command."""

import sys

from tools.cli import main

sys.exit(main())

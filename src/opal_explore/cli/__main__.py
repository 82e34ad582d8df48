"""``python -m opal_explore.cli``: the ``opal`` command."""

import sys

from opal_explore.cli import main

sys.exit(main())

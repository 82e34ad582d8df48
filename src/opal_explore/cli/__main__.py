"""``python -m opal_explore.cli``: the ``opal`` command."""

import sys

from opal_explore.cli import main

if __name__ == "__main__":  # importing the module (pkgutil.walk_packages) runs nothing
    sys.exit(main())

"""``python -m rescuemap``: the same command line as ``rescuemap`` (and ``python -m rescuemap.cli``)."""

import sys

from rescuemap.cli import main

sys.exit(main())

import sys

from rescuemap.cli import main

sys.exit(main())

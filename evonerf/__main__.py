"""`python -m evonerf` runs the CLI, like the `evonerf` console script."""

import sys

from evonerf.cli import main

sys.exit(main())

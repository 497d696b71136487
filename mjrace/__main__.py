"""``python -m mjrace``: the same command line as the ``mjrace`` console script."""

import sys

from mjrace.cli import main

sys.exit(main())

"""``python -m jaxabc``: the same as the ``jaxabc`` command."""

import sys

from jaxabc.cli import main

sys.exit(main())

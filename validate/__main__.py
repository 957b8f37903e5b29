"""``python -m validate``: the ``validate`` command (as ``python -m validate.cli``)."""

import sys

from validate.cli.main import main

sys.exit(main())

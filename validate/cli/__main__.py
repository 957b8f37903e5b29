"""``python -m validate.cli``: the ``validate`` command."""

import sys

from validate.cli.main import main

sys.exit(main())

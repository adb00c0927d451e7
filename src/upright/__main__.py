"""``python -m upright`` is the ``upright`` command."""

import sys

from upright.app.cli import main

sys.exit(main())

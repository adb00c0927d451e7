"""``python -m upright_cli`` is the ``upright`` command."""

import sys

from upright_cli import main

sys.exit(main())

"""``python -m upright`` is the ``upright`` command (``python -m upright_cli`` also catches a
Ctrl-C while the package itself is imported)."""

import sys

from upright_cli import main

sys.exit(main())

"""``python -m solver`` is the ``biaxdem`` command."""
import sys

from .cli import main

sys.exit(main())

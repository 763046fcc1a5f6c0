"""``python -m solver`` is the ``biaxdem`` command without ``serve`` (which
``service.cli`` adds: ``python -m service.cli`` is the whole command)."""
import sys

from .cli import main

sys.exit(main())

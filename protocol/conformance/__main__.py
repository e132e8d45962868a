"""Entry point of ``python -m protocol.conformance`` (see cli.py)."""

import sys

from .cli import main

sys.exit(main())

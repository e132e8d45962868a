"""Entry point of ``python -m protocol.conformance`` (see cli.py)."""

import sys

from protocol.conformance.cli import main

sys.exit(main())

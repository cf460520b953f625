"""``python -m primo.diagrams`` runs the primo CLI."""

import sys

from primo.diagrams.cli import main

sys.exit(main())

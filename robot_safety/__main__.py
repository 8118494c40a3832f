"""``python -m robot_safety`` runs the CLI."""

import sys

from robot_safety.cli import main

sys.exit(main())

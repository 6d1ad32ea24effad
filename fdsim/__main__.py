"""``python -m fdsim``: the command line."""
import sys

from fdsim.cli import main

sys.exit(main())

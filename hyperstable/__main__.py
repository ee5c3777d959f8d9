"""``python -m hyperstable``: the same as the ``hyperstable`` command."""
import sys

from hyperstable.cli import main

sys.exit(main())

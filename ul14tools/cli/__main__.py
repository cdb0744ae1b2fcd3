"""``python -m ul14tools.cli``: the ``ul14`` command."""
import sys

from . import main

if __name__ == "__main__":
    sys.exit(main())

import sys

from .cli import main

if __name__ == "__main__":  # not in the spawned workers of ``torchsurf batch --workers``
    sys.exit(main())

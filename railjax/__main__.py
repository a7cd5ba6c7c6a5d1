"""``python -m railjax``: the command line (:mod:`railjax.cli`)."""

import sys

from railjax.cli import main

if __name__ == "__main__":
    sys.exit(main())

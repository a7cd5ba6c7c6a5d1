"""Execute the notebooks in place, so that they are committed with their outputs.

    python notebooks/execute.py            # full size (the paper study alone: minutes)
    python notebooks/execute.py --small    # the reduced size the tests run (RAILJAX_SMALL=1)

The committed outputs are those of ``--small`` (2-3 seeds, runs of 30-60 m, 2 optimiser steps:
each notebook's first cell sets the sizes), which is enough to read the notebooks without running
them; the numbers of the full size are in ``railjax paper``'s report and in docs/.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main(argv: list[str] | None = None) -> int:
    """Run each notebook (all of them, or those named) and write it back with its outputs."""
    import nbformat
    from nbclient import NotebookClient

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", help="notebooks to run (default: all)")
    parser.add_argument("--small", action="store_true", help="reduced size (RAILJAX_SMALL=1)")
    args = parser.parse_args(argv)
    if args.small:
        os.environ["RAILJAX_SMALL"] = "1"
    else:
        os.environ.pop("RAILJAX_SMALL", None)
    paths = [HERE / n for n in args.names] or sorted(HERE.glob("*.ipynb"))
    for path in paths:
        nb = nbformat.read(path, as_version=4)
        start = time.perf_counter()
        # Run where the notebook lies, so that the files it writes (report/) go beside it.
        NotebookClient(nb, timeout=7200, kernel_name="python3",
                       resources={"metadata": {"path": str(HERE)}}).execute()  # fmt: skip
        nbformat.write(nb, path)
        print(f"{path.name}: {time.perf_counter() - start:.0f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())

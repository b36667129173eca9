"""Entry script of the bundled application (PyInstaller needs a script, not ``python -m``)."""
import multiprocessing
import sys

from btfstudio.cli import main

if __name__ == "__main__":
    multiprocessing.freeze_support()   # worker processes of a frozen app re-enter here
    sys.exit(main())

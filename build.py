"""Regenerate (if the inputs changed) and compile the generated C: ``python build.py [--force]``."""

from hic_sym.cli import main

if __name__ == "__main__":
    import sys

    raise SystemExit(main(["build", *sys.argv[1:]]))

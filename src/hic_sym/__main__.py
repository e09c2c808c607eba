"""``python -m hic_sym``: the ``hic-sym`` command line."""

from hic_sym.cli import main

raise SystemExit(main())

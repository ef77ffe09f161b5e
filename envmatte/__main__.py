"""``python -m envmatte``: the command line, as the ``envmatte`` script runs it."""

from envmatte.cli import main

raise SystemExit(main())

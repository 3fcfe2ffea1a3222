"""``python -m afotis_casadi``: the ``afotis`` command line."""
from .cli import main

raise SystemExit(main())

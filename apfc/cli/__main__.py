"""``python -m apfc.cli``: the ``apfc`` command."""

from apfc.cli.main import main

raise SystemExit(main())

"""``python -m apfc.cli``: the ``apfc`` command."""

from apfc.cli.door import main

raise SystemExit(main())

"""``python -m derive`` = ``apfc derive``."""
from derive.cli import main

raise SystemExit(main())

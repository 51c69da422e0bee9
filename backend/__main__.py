"""``python -m backend``: the project's single command-line entry point."""

from backend.cli import main

raise SystemExit(main())

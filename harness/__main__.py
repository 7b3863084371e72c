"""``python -m harness`` = the ``stage6dof`` command."""

from harness.cli import main

raise SystemExit(main())

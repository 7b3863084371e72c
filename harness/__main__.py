"""``python -m stage6dof.harness`` = the ``stage6dof`` command."""

from .cli import main

raise SystemExit(main())

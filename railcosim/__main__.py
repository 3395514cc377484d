"""``python -m railcosim`` is the ``railcosim`` command."""

from railcosim.harness.cli import main

raise SystemExit(main())

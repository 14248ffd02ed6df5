"""``python -m testbed.scenarios ...`` (same commands as ``vleo-hil scenario ...``)."""

from testbed.scenarios.cli import main

raise SystemExit(main())

"""``python -m sim_server.scenarios ...`` (same commands as ``vleo-hil scenario ...``)."""

from sim_server.scenarios.cli import main

raise SystemExit(main())

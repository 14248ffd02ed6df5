"""``python -m sim_server.aero build|plot ...`` (see :mod:`sim_server.aero.cli`)."""

from sim_server.aero.cli import main

raise SystemExit(main())

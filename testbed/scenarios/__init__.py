"""Reference scenarios S1-S5, campaigns and sweeps (docs/scenarios.md).

Public API:

* :func:`resolve_scenario` (id or TOML path + ``--set`` overrides) -> the one frozen
  :class:`ScenarioSetup` every level consumes; :func:`load_scenario` (the same as a
  configuration dict), :data:`SCENARIO_IDS`, :class:`ScenarioError`;
* :func:`run_scenario` (writes summary.json, timeseries.csv / grid.csv and PNGs);
* :mod:`.sweep`: Dask grids and Monte Carlo; :mod:`.hil`: the HIL level;
* :mod:`.cli`: ``add_commands(subparsers)`` for ``vleo-hil scenario ...``.
"""

from testbed.scenarios.config import SCENARIO_IDS, ScenarioError, load_scenario
from testbed.scenarios.runner import run_scenario
from testbed.scenarios.setup import ScenarioSetup, resolve_scenario

__all__ = ["SCENARIO_IDS", "ScenarioError", "ScenarioSetup", "load_scenario",
           "resolve_scenario", "run_scenario"]

"""Reference scenarios S1-S5, campaigns and sweeps (docs/scenarios.md).

Public API:

* :func:`load_scenario` (id or TOML path + dotted overrides), :data:`SCENARIO_IDS`,
  :class:`ScenarioError`;
* :func:`run_scenario` (writes summary.json, timeseries.csv / grid.csv and PNGs);
* :mod:`.sweep`: Dask grids and Monte Carlo; :mod:`.hil`: the HIL level;
* :mod:`.cli`: ``add_commands(subparsers)`` for ``vleo-hil scenario ...``.
"""

from testbed.scenarios.config import SCENARIO_IDS, ScenarioError, load_scenario
from testbed.scenarios.runner import run_scenario

__all__ = ["SCENARIO_IDS", "ScenarioError", "load_scenario", "run_scenario"]

"""The testbed: the top floor, which runs the three programs together.

The ``vleo-hil`` command line (:mod:`testbed.cli`), the supervisor of ``vleo-hil up``
(:mod:`testbed.supervisor`, its child watchdog :mod:`testbed.watchdog`), the no-loss
reconciliation of a finished run (:mod:`testbed.reconcile`), the fault commands and the
fault campaign (:mod:`testbed.fault_cli`, :mod:`testbed.fault_campaign`), the reference
scenarios with their campaign engines and HIL set-up (:mod:`testbed.scenarios`), and the
check of which install extras are present (:mod:`testbed.extras`). It may import every
floor below it (``vleo_hil`` core, ``icd``, ``drivers``, ``fsw``, ``sim_server``,
``ground``); nothing imports it (docs/architecture.md, tests/architecture/test_layout.py).
"""

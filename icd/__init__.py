"""Interface control: what the programs say to each other.

The telemetry and command dictionary (:mod:`icd.teledict`), the MAVLink 2 dialect
derived from it (:mod:`icd.dialect`, its XML and the generated module, checked in),
the uplink signing (:mod:`icd.signing`), the fault vocabulary the FSW reports
(:mod:`icd.faults`) and the fault-injection interface the simulator, the fault commands
and the console speak (:mod:`icd.fault_injection`). It imports only the standard
library, numpy, pymavlink and the core (``vleo_hil``), so ``fsw/``, ``sim_server/`` and
``ground/`` can all import it without importing each other.
"""

"""Interface control: what the flight software and the ground both speak.

The telemetry and command dictionary (:mod:`icd.teledict`), the MAVLink 2 dialect
derived from it (:mod:`icd.dialect`, its XML and the generated module, checked in),
the uplink signing (:mod:`icd.signing`) and the fault vocabulary the FSW reports
(:mod:`icd.faults`). It imports only the standard library, numpy and pymavlink, so
``fsw/`` and ``ground/`` can both import it without importing each other.
"""

"""Device codecs shared by the emulators (sim_server) and the drivers (fsw).

One module per device converts between :mod:`vleo_hil.messages` dataclasses and
the device's payload bytes: CSP/rparam payloads for the CAN devices
(:mod:`gsw600`, :mod:`gst600`, :mod:`fss`, :mod:`m315`, :mod:`ppu`,
:mod:`mpu3300`), SLIP frames for the Twinkle star tracker (:mod:`twinkle`) and
OEM7 binary logs for the OEM719 GPS (:mod:`oem719`). Decoders raise only
:class:`drivers.errors.DecodeError`; :class:`drivers.codecs.common.Receiver`
adds the sequence check and counts rejects. Layouts: docs/protocols.md.
"""

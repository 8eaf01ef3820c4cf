"""The Qorvo QM33120WDK1 UWB driver: pure parsers, device set-up, the serial service, calibration tools.

Modules (pure unless noted):

- ``framing``: bytes -> lines, bounded buffer (overlong lines dropped and counted)
- ``reports``: the parsed types (TagResult, BlockReport, Reply, DeviceEvent) and reply parsing
- ``parse_sdk10`` / ``parse_sdk11``: SDK 1.0 JSON lines / SDK 1.1 SESSION_INFO_NTF blocks
- ``parser``: ReportParser, both generations, block tracking, SI conversion -> UwbMeasurement
- ``device``: the set-up commands per generation and the reply checks
- ``link`` (I/O): the pyserial link and the set-up loop with timeouts
- ``service`` (I/O): ``uwbf uwb-driver``
- ``calibration``: Calibration (range bias, AoA correction), used by the follower and the tracker
- ``dataset`` / ``characterize``: characterization recordings, leave-one-range-out validation, figures
- ``tools`` (I/O): ``uwbf uwb calibrate-offset | characterize``

The device-level twin is ``sim.devices.qorvo.QorvoEmulator``; ``uwbf bench parser`` is ``sim.devices.bench_uwb``.
"""

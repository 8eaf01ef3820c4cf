"""The Qorvo QM33120WDK1 UWB driver: pure parsers, device set-up, the serial service, calibration tools."""

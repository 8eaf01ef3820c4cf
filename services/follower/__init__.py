"""The follower: UWB range and AoA plus the vehicle state in, PX4 setpoints and commands out.

Pure parts: ``config`` (FollowerConfig, presets), ``controllers`` (the control laws), ``safety`` (limits),
``inputs`` (validation and mounting of samples), ``core`` (FollowerCore: mission state machine). The only
I/O is in ``service`` (``uwbf follower``).
"""

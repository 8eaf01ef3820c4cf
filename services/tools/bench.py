"""`uwbf bench <name>`: benchmarks. Speed goals live here, not in timed tests."""

from __future__ import annotations

import sys

from services.commands import CommandTable, module_available

BENCHES = CommandTable("benchmark", {
    "bus": ("services.tools.bench_bus:main", "UWB measurement round trip between two processes against plain zenoh-python, and throughput"),
    "parser": ("sim.devices.bench_uwb:main", "UWB parser lines/s and line-end-to-Zenoh latency"),
    "gateway": ("services.px4_gateway.bench:main", "setpoint on Zenoh to MAVLink message latency"),
    "follower": ("services.follower.bench:main", "follower core step cost and UWB-to-setpoint latency over Zenoh"),
    "viewer": ("services.viewer.bench:main", "viewer logging cost per sample into a .rrd"),
    "evaluate": ("sim.bench:main", "evaluate speed-up over real time and per-step model costs"),
    "fleet": ("services.tools.bench_fleet:main", "N vehicles' traffic on one router (or two) with a real follower: latency, router CPU/RSS, drops"),
    "footprint": ("sim.bench_footprint:main", "CPU % and RSS of the drone's set of processes and the viewer at 1x"),
})


def available() -> list[str]:
    """The benchmarks whose module exists in this install (a drone without the viewer has no viewer bench)."""
    return [name for name in BENCHES.names() if module_available(BENCHES.registry[name].split(":")[0])]


def main(argv: list[str] | None = None) -> int:
    args = list(argv or [])
    benches = available()
    text = ("usage: uwbf bench <name> [args]   (uwbf bench <name> --help for its flags)\n\n"
            f"Benchmarks: speed goals live here, not in timed tests.\n\nbenchmarks:\n{BENCHES.listing(benches)}\n")
    if args and args[0] in ("-h", "--help"):
        sys.stdout.write(text)
        return 0
    if not args or args[0] not in benches:
        msg = f"uwbf bench: unknown benchmark {args[0]!r}\n\n" if args else ""
        sys.stderr.write(msg + text)
        return 2
    return BENCHES.run(args[0], args[1:])

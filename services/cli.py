"""`uwbf`: the umbrella command. `uwbf <command> [args]` runs any service or tool of services/commands.py."""

from __future__ import annotations

import sys

from services.commands import COMMANDS


def run(command: str, argv: list[str]) -> int:
    return COMMANDS.run(command, argv)


def version() -> str:
    from importlib.metadata import PackageNotFoundError, version as dist_version

    try:
        return dist_version("uwb-follow")
    except PackageNotFoundError:
        return "unknown (not installed)"


def usage() -> str:
    return (f"usage: uwbf <command> [args]   (uwbf <command> --help for its flags; uwbf --version)\n\n"
            f"UWB leader-follower for PX4 multicopters: services, simulation, tools.\n\ncommands:\n{COMMANDS.listing()}\n")


def main(argv: list[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    if not args:  # a command is needed: say which there are, as a usage error
        sys.stderr.write(usage())
        return 2
    if args[0] in ("-h", "--help", "help"):
        sys.stdout.write(usage())
        return 0
    if args[0] in ("-V", "--version"):
        sys.stdout.write(f"uwbf {version()}\n")
        return 0
    command, rest = args[0], args[1:]
    if command not in COMMANDS:
        import difflib

        near = difflib.get_close_matches(command, COMMANDS.names(), n=1)
        hint = f" (did you mean {near[0]!r}?)" if near else ""
        sys.stderr.write(f"uwbf: unknown command {command!r}{hint}\n\n" + usage())
        return 2
    try:
        return run(command, rest)
    except KeyboardInterrupt:
        return 130


def _entry(command: str):
    def entry() -> int:
        return run(command, sys.argv[1:])

    return entry


router_main = _entry("router")
follower_main = _entry("follower")
sim_world_main = _entry("sim-world")
uwb_driver_main = _entry("uwb-driver")
px4_gateway_main = _entry("px4-gateway")
mocap_bridge_main = _entry("mocap-bridge")
viewer_main = _entry("viewer")
record_main = _entry("record")

if __name__ == "__main__":
    raise SystemExit(main())

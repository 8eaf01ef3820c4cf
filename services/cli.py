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


def __getattr__(name: str):
    """``<command>_main``: the entry point of an installed ``uwbf-<command>`` script (pyproject.toml), e.g.
    ``router_main`` runs ``uwbf router`` with the script's arguments."""
    command = name.removesuffix("_main").replace("_", "-")
    if name.endswith("_main") and command in COMMANDS:
        return lambda: run(command, sys.argv[1:])
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


if __name__ == "__main__":
    raise SystemExit(main())

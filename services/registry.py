"""Named plug-ins imported only when asked for: control laws, sensor models, target kinds, commands.

A registry maps a name to ``"package.module:Attribute"``. ``load(name)`` imports the module and returns the
attribute (a class or a function); an unknown name or a missing module is a ValueError that names the
choices, so a command line or a settings file can show it as it is. What the attribute is called with is
each registry's own contract (written beside its table).
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Mapping
from typing import Any


class Registry(Mapping[str, str]):
    """``what``: the word for an entry in messages ("controller", "sensor.model" ...); ``entries``:
    name -> "module:attribute"."""

    def __init__(self, what: str, entries: Mapping[str, str]) -> None:
        for name, target in entries.items():
            if target.count(":") != 1:
                raise ValueError(f"{what} {name!r}: target {target!r} is not 'module:attribute'")
        self.what = what
        self._entries = dict(entries)

    def __getitem__(self, name: str) -> str:
        return self._entries[name]

    def __iter__(self) -> Iterator[str]:
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def names(self) -> list[str]:
        """The registered names, in registration order."""
        return list(self._entries)

    def choices(self) -> str:
        """``"a | b | c"``: for help texts."""
        return " | ".join(self._entries)

    def load(self, name: str) -> Any:
        """The attribute registered as ``name``; ValueError naming the choices when there is none."""
        target = self._entries.get(name)
        if target is None:
            raise ValueError(f"unknown {self.what} {name!r}: choose one of {', '.join(self._entries)}")
        module_name, attr = target.split(":")
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                raise ValueError(f"{self.what} {name!r} is not available ({module_name} is missing)") from None
            raise
        return getattr(module, attr)

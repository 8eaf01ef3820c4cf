"""The wire contract stands alone: schemas/ imports the standard library, msgspec and itself, nothing else
(an allow-list; the import-linter contracts in pyproject.toml forbid the project's own packages by name)."""

from __future__ import annotations

import sys

import grimp


def test_schemas_import_only_the_standard_library_and_msgspec():
    graph = grimp.build_graph("schemas", include_external_packages=True)
    allowed = set(sys.stdlib_module_names) | {"msgspec", "schemas"}
    outside = sorted(
        (module, imported)
        for module in graph.modules if module.startswith("schemas")
        for imported in graph.find_modules_directly_imported_by(module)
        if imported.split(".")[0] not in allowed
    )
    assert outside == []

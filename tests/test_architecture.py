"""The package's layers and its public API.

The folders of ``drake_pbds/`` are layers in the direction of use: the
library (``core``), then ``learning``, ``scenario``, ``analysis``,
``hardware`` and ``commands``. A module imports its own layer and the
layers before it, never one after it; above the core, the library is
imported by its package (``drake_pbds.core`` or the public ``drake_pbds``),
never by its modules, so that the library can be reorganised behind it.
The core reads no YAML and parses no command line.
"""

import ast
from pathlib import Path

import pytest

import drake_pbds

ROOT = Path(__file__).resolve().parents[1]
PACKAGE = ROOT / "drake_pbds"
LAYERS = ("core", "learning", "scenario", "analysis", "hardware", "commands")
CORE_FORBIDDEN = ("yaml", "argparse", "pydrake.common.yaml", "tqdm", "matplotlib")


def _imports(source: str):
    """(line, imported module) of every import in ``source``; ``from X
    import a`` counts as X.a too, so that a submodule imported by name is
    seen."""
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            yield from ((node.lineno, a.name) for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            yield node.lineno, node.module
            yield from ((node.lineno, f"{node.module}.{a.name}") for a in node.names)


def _layer(module: str) -> str | None:
    """The layer of a dotted drake_pbds module name (None: the public
    package itself, which is the core's API)."""
    parts = module.split(".")
    if parts[0] != "drake_pbds" or len(parts) == 1:
        return None
    return parts[1] if parts[1] in LAYERS else None


def violations(layer: str, source: str, where: str = "<source>") -> list[str]:
    """What is wrong with the imports of a module of ``layer``."""
    rank = LAYERS.index(layer)
    found = []
    for line, name in _imports(source):
        other = _layer(name)
        if other is not None and LAYERS.index(other) > rank:
            found.append(f"{where}:{line}: {layer} imports {name}, of the later layer {other}")
        if layer != "core" and other == "core" and name.count(".") >= 2 \
                and not name.split(".")[2][:1].isupper():
            sub = name.split(".")[2]
            if (PACKAGE / "core" / f"{sub}.py").exists() or (PACKAGE / "core" / sub).is_dir():
                found.append(f"{where}:{line}: {layer} imports the core's module {name} "
                             "(import the library from drake_pbds.core)")
        if layer == "core" and any(name == f or name.startswith(f + ".") for f in CORE_FORBIDDEN):
            found.append(f"{where}:{line}: the core imports {name}")
    return found


def _modules():
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE)
        yield path, rel.parts[0] if len(rel.parts) > 1 else None


def test_every_module_is_in_a_layer():
    loose = [str(p.relative_to(ROOT)) for p, layer in _modules()
             if layer is None and p.name != "__init__.py"]
    assert not loose, f"modules outside the layer folders {LAYERS}: {loose}"
    for _, layer in _modules():
        assert layer is None or layer in LAYERS, layer


@pytest.mark.parametrize("layer", [x for x in LAYERS if (PACKAGE / x).is_dir()])
def test_a_layer_imports_only_itself_and_the_layers_before_it(layer):
    found = []
    for path in sorted((PACKAGE / layer).rglob("*.py")):
        found += violations(layer, path.read_text(), str(path.relative_to(ROOT)))
    assert not found, "\n".join(found)


def test_the_public_package_exports_only_the_core():
    found = [name for _, name in _imports((PACKAGE / "__init__.py").read_text())
             if _layer(name) not in (None, "core")]
    assert not found, found


@pytest.mark.parametrize("layer, source, bad", [
    ("core", "from drake_pbds.scenario.config import load_scenario", "later layer scenario"),
    ("scenario", "from drake_pbds.analysis import metrics", "later layer analysis"),
    ("analysis", "import drake_pbds.commands.cli", "later layer commands"),
    ("hardware", "from drake_pbds.commands import cli", "later layer commands"),
    ("scenario", "from drake_pbds.core.tree import PbdsTree", "the core's module"),
    ("analysis", "from drake_pbds.core import tree", "the core's module"),
    ("core", "import yaml", "the core imports yaml"),
    ("core", "from pydrake.common.yaml import yaml_load_typed", "the core imports"),
])
def test_the_checker_rejects_an_upward_import(layer, source, bad):
    """The check above would fail on each of these (a check that cannot fail
    is no check)."""
    found = violations(layer, source)
    assert found and bad in found[0], found


@pytest.mark.parametrize("layer, source", [
    ("commands", "from drake_pbds.scenario.diagram import build"),
    ("scenario", "from drake_pbds.core import PbdsTree"),
    ("analysis", "from drake_pbds import PbdsTree"),
    ("core", "from drake_pbds.core.tree import PbdsTree"),
])
def test_the_checker_accepts_the_direction_of_use(layer, source):
    assert violations(layer, source) == []


def test_the_public_api_is_small_and_every_name_resolves():
    assert 20 <= len(drake_pbds.__all__) <= 45, len(drake_pbds.__all__)
    for name in drake_pbds.__all__:
        assert getattr(drake_pbds, name) is not None, name
    with pytest.raises(AttributeError):
        drake_pbds.not_a_name  # noqa: B018
    from drake_pbds import core
    for name in core.__all__:
        assert getattr(core, name) is not None, name

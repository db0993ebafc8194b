"""The plugin rule (decm_mj.plugins): built-in names, entry points of installed distributions,
``module:attribute`` strings; provenance (distribution, version, source hash); one clear error
per bad plugin."""

from __future__ import annotations

import importlib
import sys
import textwrap

import pytest

from decm_mj.plugins import BUILT_IN, ENTRY_POINT, IMPORT, PluginError, Registry


@pytest.fixture
def plugin_dir(tmp_path, monkeypatch):
    """A folder on sys.path with a loose module, a package and the metadata of an installed
    distribution that registers the package's factory as an entry point."""
    (tmp_path / "loose_plugin.py").write_text("def make():\n    return 'loose'\n")
    pkg = tmp_path / "userpkg"
    pkg.mkdir()
    (pkg / "__init__.py").write_text("")
    (pkg / "control.py").write_text("class Factories:\n    @staticmethod\n"
                                    "    def pd():\n        return 'pd'\n\n"
                                    "def make():\n    return 'pkg'\n")
    (pkg / "broken.py").write_text("raise RuntimeError('boom at import')\n")
    dist = tmp_path / "userpkg-1.2.3.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: userpkg\nVersion: 1.2.3\n")
    (dist / "top_level.txt").write_text("userpkg\n")
    (dist / "RECORD").write_text("userpkg/__init__.py,,\nuserpkg/control.py,,\n")
    (dist / "entry_points.txt").write_text(textwrap.dedent("""\
        [decm_mj.controllers]
        user-pd = userpkg.control:make
        de-ccm = userpkg.control:make
        """))
    monkeypatch.syspath_prepend(str(tmp_path))
    importlib.invalidate_caches()
    yield tmp_path
    for name in [m for m in sys.modules if m.split(".")[0] in ("userpkg", "loose_plugin")]:
        del sys.modules[name]


@pytest.fixture
def registry():
    return Registry("controller", {"de-ccm": "decm_mj.controllers.hover:LqrController"})


def test_builtin_entry_point_and_import_string_resolve(plugin_dir, registry):
    obj, src = registry.resolve("de-ccm")
    assert src.origin == BUILT_IN and src.distribution is None and obj.__name__ == "LqrController"
    obj, src = registry.resolve("user-pd")
    assert obj() == "pkg" and src.origin == ENTRY_POINT
    assert (src.distribution, src.version) == ("userpkg", "1.2.3")
    obj, src = registry.resolve("loose_plugin:make")
    assert obj() == "loose" and src.origin == IMPORT and src.distribution is None
    obj, _ = registry.resolve("userpkg.control:Factories.pd")
    assert obj() == "pd"


def test_a_builtin_name_shadows_an_entry_point_of_the_same_name(plugin_dir, registry):
    assert registry.names() == ("de-ccm", "user-pd")
    assert registry.source("de-ccm").origin == BUILT_IN
    listing = {(s.name, s.origin, s.distribution) for s in registry.listing()}
    assert listing == {("de-ccm", BUILT_IN, None), ("user-pd", ENTRY_POINT, "userpkg")}


def test_the_source_hash_follows_an_edit_of_the_plugins_package(plugin_dir, registry):
    before = registry.source("userpkg.control:make").source_sha256
    assert before and before == registry.source("user-pd").source_sha256
    (plugin_dir / "userpkg" / "helpers.py").write_text("X = 1\n")
    assert registry.source("userpkg.control:make").source_sha256 != before


@pytest.mark.parametrize("name, fragment", [
    ("nosuchpkg.mod:make", "no module named 'nosuchpkg'"),
    ("userpkg.nosuch:make", "no module named 'userpkg.nosuch'"),
    ("userpkg.control:nothing", "'userpkg.control' has no attribute 'nothing'"),
    ("userpkg.control:Factories.nope", "'userpkg.control.Factories' has no attribute 'nope'"),
    ("userpkg.broken:make", "RuntimeError: boom at import"),
    ("userpkg.control:", "is not of the form module:attribute"),
    ("no-such-controller", "unknown controller 'no-such-controller'; valid: de-ccm, user-pd"),
])
def test_bad_plugins_are_one_plugin_error_naming_the_value(plugin_dir, registry, name,
                                                           fragment):
    with pytest.raises(PluginError) as info:
        registry.resolve(name)
    assert fragment in str(info.value) and "\n" not in str(info.value)
    assert isinstance(info.value, ValueError)


def test_an_unknown_kind_is_refused():
    with pytest.raises(ValueError, match="unknown plugin kind 'sensor'"):
        Registry("sensor", {})

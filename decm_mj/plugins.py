"""Plugins: one rule to name a controller, a disturbance field or a task.

A name is resolved, in this order, as

1. a built-in name of the registry (``de-ccm``, ``paper``, ``task1`` ...);
2. a name registered by an installed distribution in the registry's entry-point group
   (``decm_mj.controllers``, ``decm_mj.disturbances``, ``decm_mj.tasks``), e.g. in its
   ``pyproject.toml``::

       [project.entry-points."decm_mj.controllers"]
       my-pd = "mypkg.control:make_pd"

3. an import string ``module:attribute`` (``mypkg.control:make_pd``, dotted attributes
   allowed), imported on first use.

Resolving gives the object and its :class:`PluginSource`: where it came from, the
distribution and version that ship it (where there is one) and a SHA-256 of its module's
source files (the module file, or every ``.py`` file of its package), so an edited editable
install is a different plugin for the content addresses of campaigns. Errors are
:class:`PluginError` (a ``ValueError``: the command line reports it in one line, exit 2),
naming the kind, the name and what is missing.
"""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.metadata as metadata
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from pathlib import Path

#: The entry-point group of each plugin kind.
ENTRY_POINT_GROUPS = {
    "controller": "decm_mj.controllers",
    "disturbance": "decm_mj.disturbances",
    "task": "decm_mj.tasks",
}
#: Where a plugin came from.
BUILT_IN, ENTRY_POINT, IMPORT = "built-in", "entry point", "import"


class PluginError(ValueError):
    """A plugin that cannot be found, imported or used (names the kind and the value)."""


@dataclass(frozen=True)
class PluginSource:
    """What a plugin name resolved to.

    kind: controller, disturbance or task; name: as given; origin: built-in, entry point or
    import; target: the ``module:attribute`` it loads; distribution, version: the installed
    distribution that provides the module (None for a loose module); source_sha256: hash of
    the module's source files (None when they cannot be read).
    """

    kind: str
    name: str
    origin: str
    target: str
    distribution: str | None
    version: str | None
    source_sha256: str | None

    def to_dict(self) -> dict:
        return asdict(self)


def raised_at(exc: BaseException) -> str:
    """" (file.py:line, in function)" of the innermost frame an exception was raised in, for
    a one-line message about a plugin's failure; "" without a traceback or when it was raised
    by decm-mj's own check of the plugin's result (the message says what was wrong)."""
    tb, last = exc.__traceback__, None
    while tb is not None:
        last, tb = tb, tb.tb_next
    if last is None:
        return ""
    code = last.tb_frame.f_code
    path = Path(code.co_filename).resolve()
    if _PACKAGE_DIR in path.parents:
        return ""
    return f" ({path.name}:{last.tb_lineno}, in {code.co_name})"


_PACKAGE_DIR = Path(__file__).resolve().parent


def _split_target(kind: str, target: str) -> tuple[str, list[str]]:
    module, sep, attr = target.partition(":")
    if not sep or not module or not attr or not all(p.isidentifier() for p in attr.split(".")):
        raise PluginError(f"{kind} plugin {target!r} is not of the form module:attribute")
    return module, attr.split(".")


def load_target(kind: str, target: str):
    """Import ``module:attribute`` and return the attribute; PluginError naming what is missing
    (the module, or the attribute in an existing module)."""
    module_name, attrs = _split_target(kind, target)
    try:
        obj = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name and (module_name == exc.name or module_name.startswith(exc.name + ".")):
            raise PluginError(f"{kind} plugin {target!r}: no module named {exc.name!r}") from None
        raise PluginError(f"{kind} plugin {target!r}: importing {module_name!r} failed: "
                          f"{type(exc).__name__}: {exc}") from exc
    except Exception as exc:  # the module raised while importing
        raise PluginError(f"{kind} plugin {target!r}: importing {module_name!r} failed: "
                          f"{type(exc).__name__}: {exc}") from exc
    for i, attr in enumerate(attrs):
        try:
            obj = getattr(obj, attr)
        except AttributeError:
            where = ".".join([module_name, *attrs[:i]])
            raise PluginError(f"{kind} plugin {target!r}: {where!r} has no attribute "
                              f"{attr!r}") from None
    return obj


def _module_files(module_name: str) -> list[Path]:
    module = sys.modules.get(module_name)
    file = getattr(module, "__file__", None)
    if not file:
        return []
    path = Path(file)
    if path.name == "__init__.py":
        return sorted(path.parent.rglob("*.py"))
    return [path]


def source_hash(module_name: str) -> str | None:
    """SHA-256 (hex) of an imported module's source files (its package's .py files for a
    package's module: the top-level package is hashed, so a helper module's edit counts)."""
    top = module_name.split(".")[0]
    files = _module_files(top) or _module_files(module_name)
    if not files:
        return None
    h = hashlib.sha256()
    root = files[0].parent
    for path in files:
        try:
            h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
        except (OSError, ValueError):
            return None
    return h.hexdigest()


@functools.lru_cache(maxsize=8)
def _packages_distributions(path: tuple[str, ...]) -> Mapping[str, list[str]]:
    """importlib's top-level package -> distributions map, once per sys.path (it scans every
    installed distribution: about a second)."""
    return metadata.packages_distributions()


def distribution_of(module_name: str) -> tuple[str | None, str | None]:
    """(distribution name, version) of the installed distribution providing the module's
    top-level package, or (None, None)."""
    top = module_name.split(".")[0]
    names = _packages_distributions(tuple(sys.path)).get(top) or []
    for name in names:
        try:
            return name, metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return None, None


class Registry:
    """The plugins of one kind: built-ins (name -> ``module:attribute``), the installed
    entry points of the kind's group, and import strings.

    builtins: the kind's built-in names and the targets they load (lazily).
    """

    def __init__(self, kind: str, builtins: Mapping[str, str]) -> None:
        if kind not in ENTRY_POINT_GROUPS:
            raise ValueError(f"unknown plugin kind {kind!r}; valid: "
                             f"{', '.join(ENTRY_POINT_GROUPS)}")
        self.kind = kind
        self.group = ENTRY_POINT_GROUPS[kind]
        self._builtins = dict(builtins)

    def entry_points(self) -> dict[str, metadata.EntryPoint]:
        """The installed entry points of this kind's group, by name (a name that is also a
        built-in is shadowed by the built-in)."""
        return {ep.name: ep for ep in metadata.entry_points(group=self.group)
                if ep.name not in self._builtins}

    @property
    def builtin_names(self) -> tuple[str, ...]:
        return tuple(self._builtins)

    def names(self) -> tuple[str, ...]:
        """Built-in names, then the installed entry points' names."""
        return self.builtin_names + tuple(sorted(self.entry_points()))

    def is_known(self, name: str) -> bool:
        """Whether ``name`` is a built-in, an installed entry point or an import string
        (whose import is not attempted here)."""
        return name in self._builtins or ":" in name or name in self.entry_points()

    def _locate(self, name: str) -> tuple[str, str]:
        if not isinstance(name, str) or not name:
            raise PluginError(f"{self.kind} must be a name, got {name!r}")
        if name in self._builtins:
            return BUILT_IN, self._builtins[name]
        if ":" in name:
            return IMPORT, name
        entry = self.entry_points().get(name)
        if entry is not None:
            return ENTRY_POINT, entry.value
        raise PluginError(f"unknown {self.kind} {name!r}; valid: {', '.join(self.names())} "
                          "or module:attribute")

    def resolve(self, name: str):
        """(object, PluginSource) for a name; PluginError if it cannot be loaded."""
        origin, target = self._locate(name)
        obj = load_target(self.kind, target)
        module_name = target.partition(":")[0]
        distribution, version = (None, None) if origin == BUILT_IN else distribution_of(
            module_name)
        return obj, PluginSource(self.kind, name, origin, target, distribution, version,
                                 source_hash(module_name) if origin != BUILT_IN else None)

    def source(self, name: str) -> PluginSource:
        """The PluginSource of a name (imports it)."""
        return self.resolve(name)[1]

    def listing(self) -> list[PluginSource]:
        """Every built-in and installed plugin of this kind, without importing them."""
        rows = [PluginSource(self.kind, n, BUILT_IN, t, None, None, None)
                for n, t in self._builtins.items()]
        for name, entry in sorted(self.entry_points().items()):
            dist = getattr(entry, "dist", None)
            rows.append(PluginSource(self.kind, name, ENTRY_POINT, entry.value,
                                     dist.name if dist else None,
                                     dist.version if dist else None, None))
        return rows


__all__ = ["BUILT_IN", "ENTRY_POINT", "ENTRY_POINT_GROUPS", "IMPORT", "PluginError",
           "PluginSource", "Registry", "distribution_of", "load_target", "source_hash"]

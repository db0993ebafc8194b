"""``decm-mj plugins``: the controllers, disturbance fields and tasks a flight can name, and
where each comes from (built in, or the installed distribution and version whose entry point
registers it). ``module:attribute`` strings are not listed: any importable one is accepted."""

from __future__ import annotations


def plugin_rows(kind: str | None = None) -> list:
    """The PluginSource of every listed plugin, per kind (controller, disturbance, task)."""
    from decm_mj.controllers.registry import CONTROLLER_PLUGINS
    from decm_mj.dynamics.catalog import DISTURBANCES
    from decm_mj.task_files import TASKS

    registries = {"controller": CONTROLLER_PLUGINS, "disturbance": DISTURBANCES, "task": TASKS}
    if kind is not None and kind not in registries:
        raise ValueError(f"unknown plugin kind {kind!r}; valid: {', '.join(registries)}")
    rows = []
    for name, registry in registries.items():
        if kind in (None, name):
            rows.extend(registry.listing())
    return rows


def plugins_command(kind: str | None = None) -> int:
    """Print one line per plugin: kind, name, origin, what it loads, its distribution."""
    rows = plugin_rows(kind)
    width = max(len(r.name) for r in rows)
    current = None
    for r in rows:
        if r.kind != current:
            current = r.kind
            print(f"{r.kind}s:")
        where = (f"{r.distribution} {r.version}" if r.distribution else "decm-mj") \
            if r.origin != "built-in" else "decm-mj"
        print(f"  {r.name:{width}s}  {r.origin:11s}  {r.target}  ({where})")
    print("any importable module:attribute is accepted too (docs/plugins.md)")
    return 0


def new_plugin_command(kind: str, name: str, out: str | None = None) -> int:
    """``decm-mj plugins new controller NAME [--out DIR]``: write the package
    (:mod:`decm_mj.commands.plugin_template`) and say how to fly, test and install it."""
    from decm_mj.commands.plugin_template import new_controller_package, package_names

    if kind != "controller":
        raise ValueError(f"unknown plugin kind {kind!r} for `plugins new`; valid: controller")
    _, module = package_names(name)
    files = new_controller_package(name, out)
    folder = files[0].parent
    print(f"wrote {folder}/: " + ", ".join(f.relative_to(folder).as_posix() for f in files))
    print(f"fly it:     PYTHONPATH={folder} decm-mj run --controller "
          f"{module}.control:make_controller --out runs/{name}")
    print(f"test it:    PYTHONPATH={folder} python -m pytest {folder}/tests")
    print(f"install it: pip install -e {folder}   (then: decm-mj run --controller {name} ...)")
    print("the contract it implements: docs/plugins.md")
    return 0


__all__ = ["new_plugin_command", "plugin_rows", "plugins_command"]

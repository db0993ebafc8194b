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


__all__ = ["plugin_rows", "plugins_command"]

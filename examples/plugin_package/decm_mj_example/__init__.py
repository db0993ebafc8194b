"""An example decm-mj plugin package: a controller (``pd-tracker``), a disturbance field
(``sine-wind``, a body force) and a task (``four-posts``), registered through entry points in
this package's pyproject.toml."""

__version__ = "0.1.0"

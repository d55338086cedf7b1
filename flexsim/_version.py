"""The one source of flexsim's version (the package, its records and logs, ``--version`` and the
wheel's metadata read it here)."""

__version__ = "0.2.0"

"""The plugins that ship with fieldsize. Registered only through entry points (see pyproject.toml)."""

"""mrta's built-in plugins, installed as the package ``mrta_plugins``.

Each is registered through the ``mrta`` entry-point group in pyproject.toml, exactly as a
third party's plugin would be; the core never imports them.
"""

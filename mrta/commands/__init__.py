"""Subcommands of the ``mrta`` CLI, one module each (found automatically by mrta.cli)."""

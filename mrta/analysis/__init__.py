"""Analyses of allocators: ``sinkhorn`` compares learned and expert bigraph weights."""

"""Shipped collision matches (TOML files, see pycoupling.matching)."""

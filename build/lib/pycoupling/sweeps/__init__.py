"""Shipped sweep files (TOML), used by name: `pycoupling sweep default`."""

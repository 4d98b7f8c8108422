"""The LIGGGHTS soft-sphere engine: decks from scenes, the watched binary,
parsers of its output (see engine.py for the order of a run)."""

"""pycoupling: sediment transport by a fluid with an event-driven hard-disk
engine and the LIGGGHTS soft-sphere engine, from the same scenes."""
__version__ = "0.1.0"

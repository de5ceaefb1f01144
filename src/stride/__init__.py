"""stride: global position for pose-only motion capture."""
__version__ = "0.1.0"

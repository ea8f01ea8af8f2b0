"""hallnav: camera-only navigation for wheeled robots in and around buildings."""

__version__ = "0.1.0"

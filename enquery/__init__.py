"""enquery: ensemble queries for preference alignment of robot navigation policies."""

__version__ = "0.1.0"

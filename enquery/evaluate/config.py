"""The reported scenes' settings (in :mod:`enquery.configs.evaluate`, import-light)."""

from enquery.configs.evaluate import EvaluateConfig

__all__ = ["EvaluateConfig"]

"""The ``enquery`` command line: thin commands that parse arguments and call the library."""

from enquery.cli import align, core, explain, pipeline, reward, train
from enquery.cli.app import app, main

__all__ = ["align", "app", "core", "explain", "main", "pipeline", "reward", "train"]

"""Every config dataclass a command takes, importable without torch, pybullet or gymnasium.

``enquery COMMAND --help`` builds its options from these classes (``enquery.cli.options``), so
they import only the standard library and the project's lowest layer (errors, limits, recipes,
configuration); the modules that run the work import them from here. One module per concept, as
in ``lerobot.configs``.
"""

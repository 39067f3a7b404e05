"""enquery: ensemble queries for preference alignment of robot navigation policies.

``import enquery`` is instant: the simulator, torch and the command line load when used
(``import enquery.envs`` registers the gymnasium id ``enquery/SocialNav-v0``). The Python API
(:mod:`enquery.hub`) is available from the top level::

    import enquery
    pairs = enquery.load_preferences("enq_labels_oracle@v0001")
"""

from typing import Any

__version__ = "0.1.0"

_API = ("PreferencePair", "Preferences", "load_policy", "load_preferences", "load_reward_model",
        "load_trajectories", "record", "record_episode", "resolve_dataset", "train_reward_model")


def __getattr__(name: str) -> Any:
    if name in _API:
        from enquery import hub

        return getattr(hub, name)
    raise AttributeError(f"module 'enquery' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_API])


__all__ = ["__version__", *_API]

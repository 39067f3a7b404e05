"""enquery: ensemble queries for preference alignment of robot navigation policies."""

__version__ = "0.1.0"


def _register() -> None:
    # By entry-point string: gymnasium imports the simulator only when the env is made.
    import gymnasium as gym

    if "enquery/SocialNav-v0" not in gym.registry:
        gym.register(id="enquery/SocialNav-v0", entry_point="enquery.envs.social_nav:SocialNavEnv")


_register()

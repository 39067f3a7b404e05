"""enquery: ensemble queries for preference alignment of robot navigation policies.

``import enquery`` is instant: the simulator, torch and the command line load when used
(``import enquery.envs`` registers the gymnasium id ``enquery/SocialNav-v0``).
"""

__version__ = "0.1.0"

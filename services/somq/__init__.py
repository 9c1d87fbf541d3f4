"""khepera.services.somq: The learning algorithm: the SOM-Q map, its configurations, rules, replay and map files."""

from khepera.services.somq import td as _td  # noqa: F401,E402  (registers the TD learner)

"""successrl's simulator bridge: serves the benchmark suites' Python simulators
(gymnasium, gymnasium-robotics, dm_control, Meta-World) to the Rust runner over pipes.

Run as ``python -m successrl_sim`` (see ``__main__.py``); ``sources.py`` builds the
environments (``own.py`` a user's own gymnasium env), ``protocol.py`` is the wire
format, ``dmc_custom.py`` holds TD-MPC2's DeepMind-Control tasks that dm_control lacks.
"""

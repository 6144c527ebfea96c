"""Built-in scenario files (package data): ``flat``, ``exp1``, ``exp2``; load with ``rt_core.world.scenario.load_scenario(name)``."""

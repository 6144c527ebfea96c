"""Built-in scenario files (package data); load with ``rt_core.world.scenario.load_scenario``."""

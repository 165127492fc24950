"""The physical world: arena, robot body and drive, sensor truth, scenarios."""

from world.scenario import Scenario, ScenarioError, default_scenario, load_scenario, parse_scenario
from world.world import World

__all__ = ["Scenario", "ScenarioError", "World", "default_scenario", "load_scenario",
           "parse_scenario"]

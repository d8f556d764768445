"""Problem-definition layer: generic NLP/MPCC containers and the problems built on them."""

from problems.mpcc import MPCC, NLP, Block
from problems.scenario import Scenario, ScenarioError, shipped_names
from problems.scenario import load as load_scenario

__all__ = ["MPCC", "NLP", "Block", "Scenario", "ScenarioError", "load_scenario", "shipped_names", "build_pushing"]


def build_pushing(scenario, **kwargs) -> MPCC:
    """Build the pushing MPCC of a scenario (name, path or :class:`Scenario`)."""
    from problems.pushing import build

    return build(load_scenario(scenario), **kwargs)

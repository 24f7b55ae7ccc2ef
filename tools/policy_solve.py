"""``policy-solve``: :mod:`policy_solver.cli` with ``--scenario FILE`` read by the agent package.

The planner (policy_solver) sits below the agent and does not read scenarios; this entry point,
which may import both, gives it the scenario's agents and places, so that the policy written is
one the agents of that scenario accept (``agent.guidance.load_policy`` checks the model's
fingerprint against their own places).
"""
from __future__ import annotations

import sys

from policy_solver import cli


def scenario_places(name: str) -> tuple[int, tuple[float, ...]]:
    """``(N, thetas)`` of a shipped scenario name or a TOML file; ValueError naming the key."""
    from agent.scenario import ScenarioError, load_scenario
    try:
        scn = load_scenario(name)
    except ScenarioError as e:
        raise ValueError(str(e)) from None
    return scn.n_agents, tuple(float(t) for t in scn.formation.thetas)


def main(argv=None) -> int:
    """Entry point of ``policy-solve`` (policy_solver/cli.py's docstring has the options)."""
    return cli.main(argv, read_places=scenario_places)


if __name__ == "__main__":
    sys.exit(main())

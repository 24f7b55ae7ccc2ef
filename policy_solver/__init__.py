"""Offline Dec-POMDP planning for the paper's formation model (policy_solver)."""
from .defaults import default_policy_path, load_default_policy  # noqa: F401  (cheap: pathlib only)

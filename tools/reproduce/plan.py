"""From specs to flights: scenarios, policies, config hashes and point keys.

A :class:`FlightConfig` is one (experiment, variant, scenario-axis value): the validated
scenario document after every override, the policy it flies and its ``config_hash`` =
SHA-256 of (scenario document, policy trees, model fingerprint). A point is one run of it:
``run`` is its random stream (run r of ``simulate(seed, first_run)`` uses
``SeedSequence(seed, spawn_key=(r,))``, so a point's result does not depend on how points are
chunked); ``run = rep * n_points + i`` for point i of the run axis. The point key hashes
(config_hash, seed, run, sigma_pos, sigma_psi): identical flights of different experiments
share one key and are flown once, and a changed scenario, model or policy gives new keys.
"""
from __future__ import annotations

import copy
import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tools.launch.scaled import places_start

from .specs import DEFAULT_H_LARGE_N, H_FOR_N, Experiment, Profile, Variant


def _digest(obj) -> str:
    text = json.dumps(obj, sort_keys=True, default=lambda o: np.asarray(o).tolist())
    return hashlib.sha256(text.encode()).hexdigest()


def policy_digest(policy) -> str:
    """Hash of a JointPolicy's trees ("none" for no policy)."""
    if policy is None:
        return "none"
    return _digest([[np.asarray(a).tolist() for a in t.actions] for t in policy.trees])


@dataclass(frozen=True)
class PolicyNeed:
    """A policy the reproduction solves itself (N != 3): JESP DP, ``restarts``, seed 0."""
    n_agents: int
    horizon: int
    thetas: tuple
    restarts: int
    seed: int = 0

    def model(self):
        from policy_solver.formation import paper_model
        return paper_model(self.n_agents, thetas=self.thetas)

    def path(self, out: Path) -> Path:
        fp = self.model().fingerprint()[:12]
        return Path(out) / "policies" / f"N{self.n_agents}_h{self.horizon}_r{self.restarts}_{fp}.json"


@dataclass
class FlightConfig:
    experiment: str
    variant: str
    axis_value: float | int | None
    raw: dict
    method: str
    n_agents: int
    horizon: int
    need: PolicyNeed | None = None       # solved by us (N != 3); None: shipped or no policy
    policy: object = None                # JointPolicy once resolved (None: engine default)
    config_hash: str | None = None
    points: list = field(default_factory=list)   # dicts: rep, i, run, sigma_pos, sigma_psi
    figures: bool = False

    @property
    def label(self) -> str:
        ax = "" if self.axis_value is None else f"-{self.axis_value:g}"
        return f"{self.experiment}-{self.variant}{ax}"


def _set(raw: dict, key: str, value) -> None:
    *head, last = key.split(".")
    node = raw
    for h in head:
        node = node.setdefault(h, {})
    node[last] = value


def build_config(exp: Experiment, var: Variant, axis_value, profile: Profile) -> FlightConfig:
    """The scenario document of one config, validated (ScenarioError on a bad override)."""
    from agent.scenario import load_scenario, scenario_from_dict
    from policy_solver.formation import default_thetas

    raw = copy.deepcopy(load_scenario(exp.scenario).raw)
    changes = dict(exp.overrides)
    changes.update(var.overrides)
    changes["guidance.method"] = var.method          # always named: never the scenario file's default
    if var.horizon is not None:
        changes["guidance.horizon"] = int(var.horizon)
    start = profile.start_on_places or exp.start_on_places
    if exp.sweep is not None and exp.sweep.param == "r_r":
        changes["formation.r_r"] = float(axis_value)
    if exp.sweep is not None and exp.sweep.param == "n_agents":
        changes["formation.thetas"] = [float(t) for t in default_thetas(int(axis_value))]
        start = True
    changes.update(profile.flights.get(exp.scenario, {}))
    for k, v in changes.items():
        _set(raw, k, copy.deepcopy(v))
    if start:
        for k, v in places_start(raw).items():
            _set(raw, k, v)
    n = len(raw["formation"]["thetas"])
    method = raw["guidance"]["method"]
    need = None
    if n != 3 and method not in ("pid", "heuristic"):
        h = H_FOR_N.get(n, DEFAULT_H_LARGE_N)
        _set(raw, "guidance.horizon", h)
        need = PolicyNeed(n, h, tuple(float(t) for t in raw["formation"]["thetas"]), profile.restarts)
    scn = scenario_from_dict(raw, source=f"{exp.name}/{var.label}")
    cfg = FlightConfig(exp.name, var.label, axis_value, scn.raw, method, n,
                       int(raw["guidance"]["horizon"]), need=need, figures=exp.figures and profile.flight_figures)
    sens = scn.sensors
    if exp.sweep is not None and exp.sweep.batched:
        vals = exp.sweep.values(profile.name)
    else:
        vals = (None,)
    reps = int(exp.reps.get(profile.name, 1))
    for rep in range(reps):
        for i, v in enumerate(vals):
            sp = float(v) if v is not None and exp.sweep.param == "sigma_pos" else float(sens.sigma_pos)
            sh = float(v) if v is not None and exp.sweep.param == "sigma_psi" else float(sens.sigma_psi)
            cfg.points.append({"rep": rep, "i": i, "run": rep * len(vals) + i,
                               "sigma_pos": sp, "sigma_psi": sh})
    return cfg


def resolve(cfg: FlightConfig, solved=None) -> FlightConfig:
    """Attach the policy (``solved``: the JointPolicy of ``cfg.need``) and compute the hash."""
    from policy_solver.formation import paper_model

    thetas = tuple(float(t) for t in cfg.raw["formation"]["thetas"])
    model = paper_model(cfg.n_agents, thetas=thetas) if cfg.n_agents >= 2 else None
    if cfg.method in ("pid", "heuristic"):
        cfg.policy, digest = None, "none"
    elif cfg.method == "safe":                              # no formation policy; its encounter policy
        from policy_solver.encounter import shipped_path
        cfg.policy, digest = None, "encounter:" + _digest(shipped_path().read_text())
    elif cfg.need is not None:
        if solved is None:
            raise ValueError(f"{cfg.label}: its N = {cfg.n_agents} policy is not solved yet")
        cfg.policy, digest = solved, policy_digest(solved)
    else:
        from policy_solver.defaults import load_default_policy
        pol = load_default_policy(cfg.n_agents, cfg.horizon, model=model)[0]
        cfg.policy, digest = None, policy_digest(pol)     # the engine loads the same file
    fp = model.fingerprint() if model is not None else "none"
    cfg.config_hash = _digest({"scenario": cfg.raw, "policy": digest, "model": fp})[:16]
    return cfg


def point_key(config_hash: str, seed: int, p: dict) -> str:
    text = f"{config_hash}|{int(seed)}|{int(p['run'])}|{p['sigma_pos']!r}|{p['sigma_psi']!r}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def configs_for(experiments, profile: Profile) -> list[FlightConfig]:
    out = []
    for exp in experiments:
        axis = exp.sweep.values(profile.name) if exp.sweep is not None and not exp.sweep.batched else (None,)
        for var in exp.variants:
            for v in axis:
                out.append(build_config(exp, var, v, profile))
    return out


def chunks(runs: list[int], size: int) -> list[list[int]]:
    """Contiguous runs (sorted), split into pieces of at most ``size``."""
    out, cur = [], []
    for r in sorted(runs):
        if cur and (r != cur[-1] + 1 or len(cur) >= size):
            out.append(cur)
            cur = []
        cur.append(r)
    if cur:
        out.append(cur)
    return out

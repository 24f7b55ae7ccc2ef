"""The shipped scenario files, the tables' dataclasses (agent/scenario_specs.py) and the schema
agree: the schema is read from the fields, every default passes its own check, a file writes a
key equal to its default only where the paper gives it ([paper]), and what a file leaves out
is the field's default (docs/guidance.md, "Scenario values where the paper is silent")."""
from __future__ import annotations

import re
import tomllib
from dataclasses import MISSING, fields
from importlib import resources

import numpy as np
import pytest

from agent import scenario_schema as S
from agent.scenario import load_scenario, shipped_scenarios
from agent.scenario_specs import (GuidanceParams, MetricsSpec, NetworkSpec, SafetySpec, SensorSpec, TrackingSpec,
                                  table_schema)

TABLES = {"guidance": GuidanceParams, "sensors": SensorSpec, "network": NetworkSpec, "metrics": MetricsSpec,
          "safety": SafetySpec, "tracking": TrackingSpec}
TOP_DEFAULTS = {k: d for k, (_, d) in S.TOP.items() if d is not S.REQUIRED and not isinstance(d, dict)}


def _text(name: str) -> str:
    return (resources.files("agent") / "scenarios" / f"{name}.toml").read_text(encoding="utf-8")


def written_defaults(text: str) -> list[tuple[str, str]]:
    """``(key, line)`` of every key a scenario file writes equal to its default (top-level keys
    and the flat tables)."""
    raw, out, table = tomllib.loads(text), [], ""
    for line in text.splitlines():
        m = re.match(r"^\[([a-z_]+)\]", line)
        if m:
            table = m.group(1)
            continue
        m = re.match(r"^([a-z_0-9]+)\s*=", line)
        if not m:
            continue
        key = m.group(1)
        if table == "":
            default = TOP_DEFAULTS.get(key, MISSING)
            value = raw.get(key)
        elif table in TABLES:
            default = {f.name: f.default for f in fields(TABLES[table])}.get(key, MISSING)
            value = raw[table].get(key)
        else:
            continue
        if default is not MISSING and value == default:
            out.append((f"{table}.{key}" if table else key, line))
    return out


@pytest.mark.parametrize("cls", TABLES.values(), ids=TABLES.keys())
def test_the_schema_is_the_dataclass_and_every_default_passes_its_check(cls):
    schema = table_schema(cls)
    assert list(schema) == [f.name for f in fields(cls)]
    for f in fields(cls):
        check, default = schema[f.name]
        assert f.metadata.get("doc"), f"{cls.__name__}.{f.name}: no text"
        if check is None:                                   # checked by agent/scenario.py (partition)
            continue
        if f.default is MISSING:
            assert default is S.REQUIRED
        else:
            assert check(f.name, f.default) == f.default, f"{cls.__name__}.{f.name}: default fails its check"


@pytest.mark.parametrize("name", shipped_scenarios())
def test_a_shipped_file_writes_a_default_only_where_the_paper_gives_it(name):
    bad = [line for key, line in written_defaults(_text(name)) if "[paper]" not in line]
    assert bad == [], f"{name}.toml: keys equal to their default without [paper] (drop them):\n" + "\n".join(bad)


@pytest.mark.parametrize("name", shipped_scenarios())
def test_what_a_file_leaves_out_is_the_fields_default(name):
    raw, scn = tomllib.loads(_text(name)), load_scenario(name)
    for table, cls in TABLES.items():
        rec = getattr(scn, table)
        for f in fields(cls):
            if f.name in raw.get(table, {}):
                continue
            assert f.default is not MISSING, f"{name}.toml: required {table}.{f.name} missing"
            assert np.all(getattr(rec, f.name) == f.default), f"{name}.toml: {table}.{f.name}"
    for key, default in TOP_DEFAULTS.items():
        if key not in raw:
            assert getattr(scn, key) == default


def test_the_reader_finds_a_default_written_without_the_paper():
    text = 'name = "x"\ndt = 0.01   # [paper]\nguidance_dt = 0.02  # [choice]\n[safety]\ngamma = 2.0  # [choice]\n' \
           'd_safe = 8.0  # [choice]\n[fleet]\naltitude = 1.0\n'
    assert [k for k, _ in written_defaults(text)] == ["dt", "guidance_dt", "safety.gamma"]

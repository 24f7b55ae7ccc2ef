"""The agent stands alone (issue #13): the on-board program imports neither the plant
emulator (simplant) nor the user tools, so it can be installed on a companion computer and
steer a real autopilot.  The checks run interpreters in which importing either package raises:
one builds the default scenario's guidance and flies one period of it; then two `uav-agent`
processes so blocked fly a lockstep flight against the emulated vehicles (the world, another
process, may import what it likes) to its end."""
from __future__ import annotations

import json
import os
import re
import subprocess
import sys

from agent_helpers import ENV, run_to_end, start_fleet

_BLOCKED = r'''
import importlib.abc, json, sys
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("simplant", "tools"):
            raise ImportError(f"blocked on board: {name}")
        return None
sys.meta_path.insert(0, Block())
import numpy as np
import agent.cli, agent.process
from agent.runner import GuidanceRunner
from agent.scenario import load_scenario
scn = load_scenario("paper-collision")
r = GuidanceRunner(scn, 0)
others = [j for j in range(scn.n_agents) if j != 0]
M = len(others)                      # the fleet's rows; the traffic rows after them stay unheard
r.peers["pos"][0, :M] = np.asarray(scn.fleet.positions, float)[others]
r.peers["stamp"][0, :M], r.peers["valid"][0, :M] = 0.0, True
out = r.step(0.0, np.asarray(scn.fleet.positions, float)[0], np.zeros(3), float(scn.fleet.headings[0]), r.gdt)
print(json.dumps({"method": r.method, "v_cmd": out["v_cmd"],
                  "loaded": sorted(m for m in sys.modules if m.split(".")[0] in ("simplant", "tools"))}))
'''


def test_agent_imports_and_steps_without_simplant_or_tools():
    p = subprocess.run([sys.executable, "-c", _BLOCKED], env={**os.environ, **ENV}, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr[-2000:]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    assert res["loaded"] == []
    assert res["method"] == "safe"          # the shipped default, with its encounter policy
    assert 10.0 < res["v_cmd"] < 80.0       # a real speed command, within the YF-22's envelope region


def test_agent_help_runs_without_simplant_or_tools():
    code = _BLOCKED.split("import numpy")[0] + "import agent.cli\nagent.cli.main(['--help'])\n"
    p = subprocess.run([sys.executable, "-c", code], env={**os.environ, **ENV}, capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert "--sysid" in p.stdout and "--connect" in p.stdout


_SITECUSTOMIZE = _BLOCKED.split("import numpy")[0]


def test_uav_agent_flies_a_vehicle_with_simplant_and_tools_blocked(tmp_path):
    block = tmp_path / "block"
    block.mkdir()
    (block / "sitecustomize.py").write_text(_SITECUSTOMIZE)     # run at every interpreter's start
    env = {"PYTHONPATH": os.pathsep.join([str(block), *filter(None, [os.environ.get("PYTHONPATH")])])}
    check = subprocess.run([sys.executable, "-c", "import simplant"], env={**os.environ, **env},
                           capture_output=True, text=True, timeout=60)
    assert check.returncode != 0 and "blocked on board: simplant" in check.stderr   # the block holds
    world, agents, _ = start_fleet(tmp_path, 2, lockstep=True, duration=4.0, agent_env=env)
    run_to_end(world, agents)
    for c in agents:
        text = c.stderr_text()
        assert "blocked on board" not in text, text[-1500:]
        assert "method safe" in text and re.search(r"stopped after (\d+) steps", text), text[-1500:]
        assert int(re.search(r"stopped after (\d+) steps", text).group(1)) >= 150   # 4 s at 50 Hz, less start-up

"""How agents and fleet-launch end and say so (issue #14; docs/sitl.md, "Ends and messages"):
agents started by hand exit 0 at the world's normal end (its vehicles' last HEARTBEATs say
MAV_STATE_POWEROFF), their last line formats the time, and a child's failure is reported with
its last whole line."""
from __future__ import annotations

import re
import sys

from agent_helpers import ENV, assert_all_gone, start_fleet
from tools.launch import procs


def test_agents_started_by_hand_exit_0_at_the_worlds_normal_end(tmp_path):
    """Real time, 3 s: the world ends at its --duration; each agent stops on its vehicle's
    power-off HEARTBEAT, exit 0 (before: the position stream stopped and it handed back, 5)."""
    world, agents, _ = start_fleet(tmp_path, 2, lockstep=False, duration=3.0)
    try:
        assert world.p.wait(timeout=60) == 0, world.stderr_text()
        codes = [c.p.wait(timeout=15) for c in agents]
    finally:
        procs.stop_all([world, *agents], grace=2)
    assert_all_gone([world, *agents])
    for c, rc in zip(agents, codes):
        text = c.stderr_text()
        assert rc == 0, text[-1500:]
        assert "powers off (HEARTBEAT MAV_STATE_POWEROFF)" in text and "handing back" not in text
        assert re.fullmatch(r"uav-agent\[\d\]: stopped after \d+ steps \(t = \d+\.\d\d s\), exit 0", c.last_line()), \
            c.last_line()


def test_a_childs_failure_is_told_by_its_last_whole_line(tmp_path):
    """The line a launcher reports starts at the start of the child's last line, whole."""
    long = "x" * 280
    c = procs.Child("child", [sys.executable, "-c",
                              f"import sys; sys.stderr.write('uav-agent[1]: up: vehicle ..., real time, method hybrid\\n"
                              f"uav-agent[1]: {long} end of the story\\n\\n'); sys.exit(5)"], tmp_path, env=ENV)
    assert c.p.wait(timeout=30) == 5
    procs.stop_all([c])
    whole = f"uav-agent[1]: {long} end of the story"
    assert c.last_line(limit=1000) == whole
    assert c.last_line() == whole[:297] + "..." and len(c.last_line()) == 300
    empty = procs.Child("quiet", [sys.executable, "-c", "pass"], tmp_path, env=ENV)
    empty.p.wait(timeout=30)
    procs.stop_all([empty])
    assert empty.last_line() == "(no output)"

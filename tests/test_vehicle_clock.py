"""agent/vehicle_clock.py on its own: which vehicle stamps the guidance steps on (no sockets).

``Flight`` plays the agent process's part: it steps on STEP, forgets its last step on a
resync, and keeps the jump texts and resync reasons it was handed. The agent in a process
against a hand-driven vehicle: tests/test_agent_clock.py.
"""
from __future__ import annotations

import numpy as np
import pytest

from agent.vehicle_clock import EARLY, IGNORE, STEP, VehicleClock

GDT = 0.02


class Flight:
    def __init__(self, lockstep: bool):
        self.clock = VehicleClock(GDT, lockstep)
        self.t_last = None
        self.steps = 0
        self.jumps: list[str] = []
        self.resyncs: list[str] = []

    def feed(self, t: float) -> str:
        v = self.clock.judge(t, self.t_last, started=self.steps > 0)
        if v.jump is not None:
            self.jumps.append(v.jump)
        if v.resync:
            self.resyncs += v.resync
            self.t_last = None
        if v.action == STEP:
            self.t_last = t
            self.steps += 1
        return v.action

    def fly(self, stamps) -> list[str]:
        return [self.feed(float(t)) for t in stamps]


def flown(lockstep: bool, until: float = 3.0) -> Flight:
    f = Flight(lockstep)
    assert f.fly(np.arange(0.0, until + 1e-9, GDT).round(2)) == [STEP] * (round(until / GDT) + 1)
    assert f.t_last == until and f.jumps == [] and f.resyncs == []
    return f


def test_the_documented_numbers():
    # docs/network.md, "Faults, clocks, the vehicle link peer"
    assert (VehicleClock.JUMP_BACK, VehicleClock.JUMP_AHEAD) == (1.0, 10.0)
    assert (VehicleClock.RESYNC_AFTER, VehicleClock.JOIN_AFTER) == (3, 1.0)


def test_a_reorder_within_1_s_is_ignored_not_taken_for_a_jump():
    f = flown(lockstep=False)
    assert f.fly([2.5, 2.01, 3.0]) == [EARLY] * 3          # late / repeated: no step, no count
    assert f.jumps == [] and f.resyncs == [] and f.t_last == 3.0
    assert f.fly([3.02]) == [STEP]                          # and the flight goes on
    assert f.fly([2.0]) == [IGNORE]                         # more than 1 s back: a jump
    assert f.jumps == ["time 2.000 s, last step 3.020 s"]


def test_lockstep_any_step_back_is_a_jump():
    f = flown(lockstep=True)
    assert f.fly([3.0]) == [EARLY]                          # t_k repeated: answered again, not stepped
    assert f.fly([2.98]) == [IGNORE] and len(f.jumps) == 1


def test_guidance_rate_gate():
    f = flown(lockstep=False)                               # real time: 0.9 guidance period
    assert f.fly([3.017, 3.019]) == [EARLY, STEP]
    f = flown(lockstep=True)                                # lockstep: half a period
    assert f.fly([3.009, 3.011]) == [EARLY, STEP]


def test_a_jump_is_ignored_until_resync_after_agreeing_stamps():
    f = flown(lockstep=False)
    assert f.fly([13.0, 13.02]) == [STEP, STEP]             # 10 s ahead is still the same clock
    assert f.fly([200.0, 200.02]) == [IGNORE, IGNORE]
    assert f.jumps == ["time 200.000 s, last step 13.020 s"] and f.resyncs == []   # counted once
    assert f.fly([200.04]) == [STEP]                        # the 3rd agreeing stamp: followed
    assert f.resyncs == ["vehicle clock jumped: 13.020 s -> 200.040 s"] and len(f.jumps) == 1
    assert f.fly([200.06]) == [STEP] and f.resyncs == ["vehicle clock jumped: 13.020 s -> 200.040 s"]


@pytest.mark.parametrize("between", [[13.04], [500.0], [201.5]],
                         ids=["back on the old clock", "another far stamp", "more than 1 s on"])
def test_stamps_that_do_not_agree_start_the_count_again(between):
    f = flown(lockstep=False)
    f.fly([13.0, 13.02])
    assert f.fly([200.0, 200.02]) == [IGNORE, IGNORE]
    f.fly(between)
    assert f.fly([200.04]) == [IGNORE] and f.resyncs == []
    assert len(f.jumps) == 2 + (between != [13.04])         # each new candidate counted once


@pytest.mark.parametrize("lockstep,stamps", [(True, [0.0, 0.0, 0.0]), (False, [0.0, 0.02, 0.04])])
def test_a_reset_is_confirmed_and_followed(lockstep, stamps):
    f = flown(lockstep)
    assert f.fly(stamps) == [IGNORE, IGNORE, STEP]
    assert f.jumps == ["time 0.000 s, last step 3.000 s"]
    assert f.resyncs == [f"vehicle clock reset: 3.000 s -> {stamps[-1]:.3f} s"]
    assert f.t_last == stamps[-1]
    assert f.fly([stamps[-1] + GDT]) == [STEP] and len(f.resyncs) == 1   # the new clock is ours
    assert f.fly([0.7]) == [STEP] and len(f.resyncs) == 1                # no join after a reset


def test_join_after_1_s():
    f = Flight(lockstep=True)
    assert f.fly([1.0, 1.02]) == [STEP, STEP] and f.resyncs == []          # a start at 1 s: no join
    f = Flight(lockstep=True)
    assert f.fly([30.0, 30.02]) == [STEP, STEP]
    assert f.resyncs == ["joining a flight in progress at t = 30.00 s"] and f.jumps == []


def test_join_is_said_once_while_no_step_is_run():
    clock = VehicleClock(GDT, lockstep=False)
    # the agent's first steps refused (safety gate): its last step stays None, no step run
    assert clock.judge(30.0, None, started=False).resync == ("joining a flight in progress at t = 30.00 s",)
    v = clock.judge(30.02, None, started=False)
    assert (v.action, v.jump, v.resync) == (STEP, None, ())

"""The air the safe guidance flies in (docs/safety.md, "Rough air"): its spacing widened for the
turbulence the flight is briefed for (a scenario's ``[wind] turbulence``), and the envelope of
wind and turbulence it accepts for the aircraft that fly it (:func:`filters`).

The barrier keeps separation against what the aircraft are commanded to do; a gust moves an
aircraft with the air, and no command takes that back faster than the airframe's climb rate
and acceleration allow. Measured over 80 s of formation flight at 100 m (the Dryden gusts of
simplant/wind.py, neighbours 20 m apart), the altitude of each aircraft wanders with a standard
deviation of about 1.6 ``sigma_w`` and the altitude difference of two neighbours with about 1.2
``sigma_w`` (light 0.9 m, moderate 1.8 m, severe 2.7 m; the largest 3.4, 6.8 and 10.2 m), the
horizontal place error reaches 2.2, 4.4 and 8.2 m. So in turbulence of vertical intensity
``sigma_w`` the vertical spacing is scaled by ``f = 1 + rough_v sigma_w / v_sep``: ``v_sep`` and
the layers' step ``layer_h`` both by ``f`` (the headroom between a layer's pair and the
exemption grows with them), and the horizontal separation grows by ``rough_h sigma_u``.

The spacing is part of the plan, so every agent must compute the same one: it comes from the
briefed level (the scenario every agent reads), not from each agent's own gust measurement.
Calm air (``turbulence = "none"``) leaves every value exactly as set.

**The wind envelope.** The formation's places move over the ground at the reference's speed
(``v_r``, plus ``|omega_r| r_r`` on the outside of a turn); in a mean wind ``W`` an aircraft
holding its place flies the airspeed ``|v_place - W|``. Within ``airspeed_margin`` of ``v_min`` it
has no braking left (the barrier's authority along the track is what the speed limits leave) and
gusts take it to the stall limit; within the margin of ``v_max`` it cannot catch up. Measured: a
15 m/s tailwind on the 42 m/s reference leaves the YF-22 at 25-27 m/s (``v_min`` 25) and the
falsifier finds pairs below r_p there. :func:`check_envelope` refuses a flight of the safe
guidance whose reference needs an airspeed outside ``[v_min + airspeed_margin, v_max -
airspeed_margin]`` in its mean wind, or that is briefed for severe turbulence (the falsifier
still brings pairs below r_p there at the widened spacing; ``safety.envelope = false`` flies
either anyway);
:func:`max_wind` is the strongest wind from a direction that the envelope accepts.

The Dryden intensities are those of MIL-HDBK-1797 sec. 3.7 below 1000 ft (the plant's gusts,
simplant/wind.py, use the same table): with ``h`` in feet and ``W20`` the wind at 20 ft,
``sigma_w = 0.1 W20``, ``sigma_u = sigma_w / (0.177 + 0.000823 h)^0.4``, ``L_w = h``, ``L_u =
h / (0.177 + 0.000823 h)^1.2``.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

FT = 0.3048            #: m per ft
KT = 0.514444          #: m/s per knot
#: W20, the wind at 20 ft that sets the turbulence intensity (MIL-HDBK-1797 fig. 10)
W20_KT = {"none": 0.0, "light": 15.0, "moderate": 30.0, "severe": 45.0}
LEVELS = tuple(W20_KT)


def filters(method: str, safety) -> bool:
    """Does an aircraft flying ``method`` run the safety layer (the safe method, or any with
    ``filter_all_methods``)?"""
    return method == "safe" or safety.filter_all_methods


def dryden_params(level: str, altitude_m: float) -> tuple[float, float, float, float]:
    """``(sigma_u, sigma_w, L_u, L_w)`` (m/s, m) of the low-altitude Dryden model (module
    docstring) at ``altitude_m`` (kept within 10-1000 ft, the model's range)."""
    h = min(max(altitude_m / FT, 10.0), 1000.0)
    k = 0.177 + 0.000823 * h
    sigma_w = 0.1 * W20_KT[level] * KT
    return sigma_w / k ** 0.4, sigma_w, h / k ** 1.2 * FT, h * FT


def spaced(safety, turbulence: str, altitude_m: float):
    """``safety`` (a ``SafetySpec``) with ``d_safe``, ``v_sep`` and ``layer_h`` widened for
    ``turbulence`` at ``altitude_m`` (module docstring); unchanged in calm air or with
    ``rough_air`` off."""
    if not safety.rough_air or turbulence == "none":
        return safety
    su, sw, _, _ = dryden_params(turbulence, altitude_m)
    f = 1.0 + safety.rough_v * sw / safety.v_sep
    return replace(safety, d_safe=safety.d_safe + safety.rough_h * su, v_sep=safety.v_sep * f,
                   layer_h=safety.layer_h * f)


def airspeed_span(scn, speed: float, from_deg: float, track=None) -> tuple[float, float]:
    """The smallest and largest airspeed (m/s) the formation's places need over the flight in a
    mean wind of ``speed`` from ``from_deg`` (module docstring): the reference sampled every
    second, each place's ground speed within ``v_r +- |omega_r| r_r`` along the reference's
    heading (``track``: the reference sampled so, when the caller has it)."""
    tr = _track(scn) if track is None else track
    c = math.radians(from_deg)
    wn, we = -speed * math.cos(c), -speed * math.sin(c)
    lo, hi = math.inf, -math.inf
    for s in (tr.v - np.abs(tr.omega) * scn.formation.r_r, tr.v + np.abs(tr.omega) * scn.formation.r_r):
        a = np.hypot(s * np.cos(tr.psi) - wn, s * np.sin(tr.psi) - we)
        lo, hi = min(lo, float(a.min())), max(hi, float(a.max()))
    return lo, hi


def _track(scn):
    from ..reference import reference_trajectory
    return reference_trajectory(scn, np.arange(0.0, scn.duration + 1.0, 1.0))


#: the turbulence levels the safe guidance flies at its spacing (module docstring): severe
#: turbulence brings pairs below r_p in the falsifier's search even at the widened spacing
ENVELOPE_LEVELS = ("none", "light", "moderate")


def check_envelope(scn) -> None:
    """Raise ``ScenarioError`` (one line, naming ``wind.speed`` or ``wind.turbulence``) when an
    aircraft of ``scn`` flies the safe guidance and its air leaves the envelope (module
    docstring): a mean wind that leaves no airspeed margin, or severe turbulence."""
    from ..scenario_schema import fail
    sf, w = scn.safety, scn.wind
    if not sf.envelope or not any(filters(m, sf) for m in scn.methods):
        return
    if w.turbulence not in ENVELOPE_LEVELS:
        raise fail("wind.turbulence", w.turbulence, "outside the safe guidance's envelope (up to moderate: in severe "
                   "turbulence the falsifier brings pairs below r_p at 20 m places, docs/safety.md \"Rough air\"); "
                   "safety.envelope = false flies it anyway")
    if w.speed == 0.0:
        return
    lo, hi = airspeed_span(scn, w.speed, w.from_deg)
    a_lo, a_hi = scn.airframe.v_min + sf.airspeed_margin, scn.airframe.v_max - sf.airspeed_margin
    if lo < a_lo or hi > a_hi:
        need, lim = (lo, f"below v_min + safety.airspeed_margin = {a_lo:g}") if lo < a_lo else \
            (hi, f"above v_max - safety.airspeed_margin = {a_hi:g}")
        raise fail("wind.speed", w.speed, f"from {w.from_deg:g} deg the formation's places need {need:.1f} m/s of airspeed, "
                   f"{lim} m/s (outside the safe guidance's envelope: docs/safety.md \"Rough air\"; "
                   f"at most {max_wind(scn, w.from_deg):.1f} m/s from there, or safety.envelope = false)")


def max_wind(scn, from_deg: float, upto: float = 100.0) -> float:
    """The strongest mean wind (m/s) from ``from_deg`` that the wind envelope accepts for ``scn``
    (bisection to 1 cm/s)."""
    a_lo, a_hi = scn.airframe.v_min + scn.safety.airspeed_margin, scn.airframe.v_max - scn.safety.airspeed_margin
    tr = _track(scn)
    ok = lambda s: (lambda r: r[0] >= a_lo and r[1] <= a_hi)(airspeed_span(scn, s, from_deg, tr))  # noqa: E731
    if not ok(0.0):
        return 0.0
    lo, hi = 0.0, upto
    if ok(hi):
        return hi
    while hi - lo > 0.01:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo

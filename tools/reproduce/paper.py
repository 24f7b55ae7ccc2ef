"""The paper's reported numbers, each with its source (docs/paper.md §4; seed paper Sec. 5).

Per-agent values are tuples in agent order 1, 2, 3. Nothing here is used to tune anything:
the report only prints these beside our measurements.
"""
from __future__ import annotations

#: Sec. 5.1: MADP Toolbox JESP on an Intel i5 2.3 GHz, and the "optimized value of 0".
SOLVER = {
    "source": "Sec. 5.1",
    "seconds": {2: 0.17, 3: 2.04},
    "value": 0.0,
}

#: Table 5 (Sec. 5.2): SSE (m) and settling time (s) per agent, paper-tracking.
TABLE5 = {
    "source": "Sec. 5.2, Table 5",
    "hybrid": {"sse": (0.92, 0.53, 0.91), "settling_time": (85.53, 50.01, 87.77)},
    "decpomdp": {"sse": (1.77, 2.53, 1.68), "settling_time": (21.41, 15.01, 26.46)},
}

#: Table 6 (Sec. 5.3): MDBA (m), collision, longest time in the danger zone (s), paper-collision.
TABLE6 = {
    "source": "Sec. 5.3, Table 6",
    "pid": {"mdba": 0.31, "collision": True, "danger_time_max": 0.93},
    "heuristic": {"mdba": 1.09, "collision": True, "danger_time_max": 2.32},
    "decpomdp": {"mdba": 3.186, "collision": False, "danger_time_max": 1.64},
    "hybrid": {"mdba": 3.99, "collision": False, "danger_time_max": 0.43},
}

#: Fig. 14 / Sec. 5.3 text: 3 policy activations after the swap, the longest 0.43 s.
FIG14 = {"source": "Sec. 5.3, Fig. 14", "activations": 3, "longest_s": 0.43}

#: Table 7 (Sec. 5.4): MSE (m^2) per agent on the Zhang-model flight. The table prints six
#: unlabelled rows; the text says the hybrid has the better mean, so the first three rows
#: (mean 3.34e5) are read as the hybrid and the last three (mean 4.37e5) as Zhang et al. [61].
TABLE7 = {
    "source": "Sec. 5.4, Table 7 (row labels inferred, see module docstring)",
    "hybrid": {"mse": (3.28e5, 2.34e5, 4.39e5)},
    "zhang61": {"mse": (4.16e5, 4.40e5, 4.55e5)},
}

#: Table 8 (Sec. 5.5): h = 2 vs h = 3; tracking per agent, collision per fleet.
TABLE8 = {
    "source": "Sec. 5.5, Table 8",
    "h2": {"sse": (1.85, 3.33, 1.86), "mse": (180.70, 602.07, 188.74),
           "settling_time": (132.78, 172.94, 134.95),
           "danger_time_max": 0.75, "mdba": 1.65, "collision": True},
    "h3": {"sse": (0.92, 0.53, 0.91), "mse": (49.64, 20.13, 52.16),
           "settling_time": (85.53, 50.01, 87.77),
           "danger_time_max": 0.43, "mdba": 3.99, "collision": False},
}

#: Sweeps (Secs. 5.2.1, 5.3.1, 5.5.1): sigma 0..2 m in 101 points.
SWEEPS = {
    "source": "Secs. 5.2.1, 5.3.1, 5.4.1, 5.5.1; Figs. 10, 15, 16, 18, 20",
    "points": 101,
    "sigma_max": 2.0,
    "h3_collision_points": 2,          # "only two points (sigma > 1.6 m)", 1.60 <= sigma <= 1.65
    "h3_collision_sigma": (1.60, 1.65),
    "h2_collision_points": 20,         # "20 of the 101 tested points"
}

#: Radii of the experiments (Secs. 5.2-5.4).
RADII = {"paper-tracking": {"r_d": 7.0, "r_s": 3.0, "r_p": 5.0},
         "paper-collision": {"r_d": 7.0, "r_s": 3.0, "r_p": 5.0},
         "zhang": {"r_d": 60.0, "r_s": 3.0, "r_p": 5.0}}

"""Sum-up rounding of the relaxed gear weights into a gear schedule the plant accepts.

Sum-up rounding (Sager 2009) picks, stage by stage, the gear whose accumulated relaxed weight most
exceeds what the schedule has given it so far, so that the schedule's running integral follows the
relaxation's within a bound that shrinks with the grid. Here a change is kept only where the plant
would make it: not while a shift is in progress (a shift lasts `shift_stages` stages, the 1 s traction
interruption), and only where the FMU's rule accepts the request at the stage's speed (no over-speed,
no lugging upshift: `allowed`). So the gear is the one of largest deficit among those the plant can be
in at that stage (the gear it is in, and where no shift is in progress every change the rule accepts);
the others' deficits carry on. (Holding the gear whenever the largest deficit's was refused held third
gear on ARTEMIS Urban from 2 to 5 m/s, up to its governor speed, while the relaxation spread its weight
over fifth and sixth, below their idle speed: no schedule in those gears could follow.)
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

# (speed [m/s], gear from, gear to; 1-based) -> the plant accepts the request
ShiftRule = Callable[[float, int, int], bool]


def sum_up_rounding(weights: np.ndarray, speed: np.ndarray, gear0: int, allowed: ShiftRule,
                    shift_stages: int, dwell_stages: int = 0) -> np.ndarray:
    """(K, G) relaxed weights and the (≥ K) node speeds -> (K,) 1-based gears. With a dwell of D stages, a
    change is made at most every max(D, shift_stages) stages, and at each stage where one may be made the gear
    is scored by its deficit plus its relaxed weight over the next D − 1 stages, the ones it would be held for
    (D = 0: plain sum-up rounding)."""
    n_stages, n_gears = weights.shape
    deficit = np.zeros(n_gears)
    gears = np.empty(n_stages, dtype=int)
    gear, busy = gear0, 0
    for k in range(n_stages):
        deficit += weights[k]
        v = float(speed[k])
        can = [g for g in range(1, n_gears + 1) if g == gear or (busy == 0 and allowed(v, gear, g))]
        score = deficit + weights[k + 1:k + max(dwell_stages, 1)].sum(axis=0)
        best = max(can, key=lambda g: score[g - 1])
        if best != gear:
            gear, busy = best, max(shift_stages, dwell_stages)
        busy = max(busy - 1, 0)
        gears[k] = gear
        deficit[gear - 1] -= 1.0
    return gears


def held_where_refused(gears: np.ndarray, speed: np.ndarray, gear0: int, allowed: ShiftRule,
                       shift_stages: int) -> np.ndarray:
    """A stage gear sequence (K,) the plant follows: each change made at the first stage where the rule
    accepts it at the stage's start speed and no shift is in progress, the gear held until then."""
    out = np.empty(len(gears), dtype=int)
    gear, busy = gear0, 0
    for k, want in enumerate(np.asarray(gears, int)):
        if want != gear and busy == 0 and allowed(float(speed[k]), gear, int(want)):
            gear, busy = int(want), shift_stages
        busy = max(busy - 1, 0)
        out[k] = gear
    return out

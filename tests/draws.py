"""Agreement bounds over several fresh random draws (the sim engine's tests).

The sim engine's PSNR against the reference has a long low tail on random views (a box face
seen nearly edge-on, a threshold pixel flipped by a 7-bit weight): a bound set a few dB under
the minimum of a few hundred draws still fails now and then on one fresh draw. So these
tests state their bound on the median of DRAWS fresh draws, and every draw must stay above
the bound less FLOOR_DB: a case that far below is a broken case, not the tail. (The deepest
tail seen: sim MIP on a smooth volume seen nearly face-on along z, 11.1 dB under its 48 dB
bound; the same view gave 37-53 dB on 12 other volumes, identically before and after this
session's sim changes.)
"""
from __future__ import annotations

import numpy as np

DRAWS = 5
FLOOR_DB = 15.0


def assert_draws(draw, bound: float, what: str, n: int = DRAWS, floor_db: float = FLOOR_DB) -> list[float]:
    """draw(rng) -> (psnr, description of the case); asserts median >= bound and every
    draw >= bound - floor_db; returns the PSNRs."""
    seeds = [int(np.random.SeedSequence().entropy) % 2**63 for _ in range(n)]  # fresh, and shown on failure
    results = [(*draw(np.random.default_rng(seed)), seed) for seed in seeds]
    ps = sorted(float(r[0]) for r in results)
    median = ps[len(ps) // 2]
    worst_p, worst_what, worst_seed = min(results, key=lambda r: r[0])
    worst_case = f"{worst_what} (np.random.default_rng({worst_seed}))"
    shown = ", ".join(f"{p:.1f}" for p in ps)
    assert median >= bound, (f"{what}: median PSNR {median:.1f} dB < {bound} over {n} draws ({shown}); "
                             f"worst: {worst_case}")
    assert worst_p >= bound - floor_db, (f"{what}: a draw at {worst_p:.1f} dB, more than {floor_db} dB under the "
                                         f"bound {bound} ({shown}): {worst_case}")
    return ps

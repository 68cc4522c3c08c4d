"""The StreamFrames level controller, driven with made-up frame costs (no server, no clock)."""
import itertools

import pytest

from cube3_server.frame_rate import BUDGET_SHARE, UP_HEADROOM, FrameRateController, ladder, start_rung


def cost_model(full_s: float, fixed_s: float = 0.004):
    """Seconds of a frame at a rung: a fixed part (encode, hand-off) plus full_s x the rung's cost."""
    return lambda r: fixed_s + full_s * r.cost


def run(ctl: FrameRateController, cost, frames: int) -> list[int]:
    rungs = []
    for _ in range(frames):
        r = ctl.rung
        rungs.append(r)
        ctl.observe(r, cost(ctl.rungs[r]))
    return rungs


def test_the_ladder_goes_from_full_to_the_floor_with_falling_cost():
    rungs = ladder(512, 128, 80, 50)
    assert (rungs[0].scale, rungs[0].sd_scale, rungs[0].quality) == (1.0, 1.0, 80)
    assert rungs[-1].scale == 0.25 and rungs[-1].quality == 50
    costs = [r.cost for r in rungs]
    assert all(b < a for a, b in itertools.pairwise(costs)), costs
    mesh = ladder(512, 128, 80, 50, sampled=False)
    assert all(r.sd_scale == 1.0 for r in mesh) and len({r.scale for r in mesh}) == len(mesh)
    with pytest.raises(ValueError, match="min_width 0"):
        ladder(512, 0, 80, 50)


@pytest.mark.parametrize("full_s", [0.110, 0.030, 0.300])
def test_converges_to_the_finest_rung_that_holds_the_target(full_s):
    rungs = ladder(512, 128, 80, 50)
    ctl = FrameRateController(30, rungs, start=start_rung(rungs, 0.5, 2.0))
    cost = cost_model(full_s)
    trace = run(ctl, cost, 300)
    final = trace[-1]
    budget = BUDGET_SHARE / 30
    assert cost(rungs[final]) <= budget, (final, cost(rungs[final]))
    if final > 0:  # not needlessly coarse: the finer rung would not fit with headroom
        assert cost(rungs[final - 1]) > UP_HEADROOM * budget
    assert trace[-50:] == [final] * 50


def test_cheap_work_climbs_to_full_resolution_one_rung_at_a_time():
    rungs = ladder(256, 64, 80, 50)
    ctl = FrameRateController(30, rungs, start=len(rungs) - 1)
    trace = run(ctl, cost_model(0.002, 0.001), 200)
    assert trace[-1] == 0
    assert all(b >= a - 1 for a, b in itertools.pairwise(trace)), "went up more than one rung at once"


def test_no_oscillation_on_steady_work():
    """A cost the ladder's model gets wrong (a large fixed part): the rung above the one that
    holds looks affordable but is not; it is tried, left, and tried again ever more rarely."""
    rungs = ladder(512, 128, 80, 50)
    ctl = FrameRateController(30, rungs)
    trace = run(ctl, cost_model(0.060, 0.012), 1200)
    changes = [i for i, (a, b) in enumerate(itertools.pairwise(trace)) if a != b]
    late = [i for i in changes if i >= 200]
    assert len(late) <= 6, late  # two probes (up and back) at most after 200 frames
    settled = max(set(trace[-300:]), key=trace[-300:].count)
    assert trace[-300:].count(settled) >= 290


def test_never_below_the_floor():
    rungs = ladder(512, 200, 80, 50)
    ctl = FrameRateController(60, rungs)
    trace = run(ctl, cost_model(5.0), 100)  # hopeless: even the floor is too slow
    assert trace[-1] == len(rungs) - 1
    assert round(rungs[trace[-1]].scale * 512) >= 200


def test_the_target_is_checked():
    with pytest.raises(ValueError, match="target_fps = 0"):
        FrameRateController(0, ladder(64, 16, 80, 50))
    with pytest.raises(ValueError, match="cost_s = nan"):
        FrameRateController(30, ladder(64, 16, 80, 50)).observe(0, float("nan"))

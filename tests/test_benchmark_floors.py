"""The arithmetic behind the evaluation benchmark's floors (benchmarks/eval_cost.py --stages): what the rate
needed for parity with the reference agent means, and when no rate suffices. Nothing here is timed."""

from __future__ import annotations

import pytest

from benchmarks.eval_cost import _floor_us_per_aircraft_step, _outside_us_per_aircraft_step, _parity_gflops
from benchmarks.workers import MATMUL_PATHS, matmul_gflops


def repeat(cpu_s: float, forward_us_per_row: float, rows: float = 90_000.0, steps: float = 100_000.0) -> dict:
    """One repeat's figures as a worker reports them: a day of ``cpu_s`` CPU seconds, of which the forward pass
    took ``forward_us_per_row`` per row (split over two stages)."""
    return {"cpu_s_per_day": cpu_s, "stages_us_per_row": {"a": forward_us_per_row / 2, "b": forward_us_per_row / 2},
            "forward_rows_per_day": rows, "aircraft_steps_per_day": steps, "multiply_adds_per_row": 200_000}


def test_outside_cost_is_the_day_without_its_forward_pass():
    r = repeat(cpu_s=1.0, forward_us_per_row=5.0)
    # 1 s a day, 0.45 s of it forward (90 k rows x 5 us): 0.55 s over 100 k aircraft-steps
    assert _outside_us_per_aircraft_step(r) == pytest.approx(5.5)


def test_at_the_parity_rate_the_floor_is_the_reference_cost():
    rs = [repeat(cpu_s=1.0, forward_us_per_row=5.0), repeat(cpu_s=1.1, forward_us_per_row=5.5)]
    ref_us = 7.0
    rate = _parity_gflops(rs[:1], ref_us)
    assert rate is not None and rate > 0
    assert _floor_us_per_aircraft_step(rs[:1], rate) == pytest.approx(ref_us)
    # a faster product gives a lower floor, a slower one a higher
    assert _floor_us_per_aircraft_step(rs[:1], 2 * rate) < ref_us < _floor_us_per_aircraft_step(rs[:1], rate / 2)
    assert _floor_us_per_aircraft_step(rs, None) is None  # a path this torch does not have


def test_no_rate_suffices_when_the_cost_outside_the_network_exceeds_the_reference():
    r = repeat(cpu_s=1.0, forward_us_per_row=5.0)  # 5.5 us per aircraft-step outside the forward pass
    assert _parity_gflops([r], ref_us=5.0) is None
    assert _parity_gflops([r], ref_us=5.6) is not None


def test_matmul_paths():
    with pytest.raises(ValueError, match="unknown matrix-product path 'fp8'"):
        matmul_gflops(0.01, "fp8")
    rate = matmul_gflops(0.01, MATMUL_PATHS[0])
    assert rate is not None and rate > 0

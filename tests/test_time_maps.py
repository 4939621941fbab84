"""Time maps (timewarp): slopes, knots and refusals pinned with values worked out by hand."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from mocap2usd.errors import UsageError
from mocap2usd.motion.timewarp import TimeMap, _pchip_slopes, build_time_map, composed_map


def test_inner_slopes_are_the_weighted_harmonic_mean_of_the_two_secants():
    # h = (1, 2), secants (1, 2): w1 = 2·2 + 1 = 5, w2 = 2 + 2·1 = 4, d = 9 / (5/1 + 4/2)
    d = _pchip_slopes(np.array([0.0, 1.0, 3.0]), np.array([0.0, 1.0, 5.0]))
    assert d[1] == pytest.approx(9 / 7, rel=1e-12)
    # secants (2, 1): d = 9 / (5/2 + 4/1) = 18 / 13
    d = _pchip_slopes(np.array([0.0, 1.0, 3.0]), np.array([0.0, 2.0, 4.0]))
    assert d[1] == pytest.approx(18 / 13, rel=1e-12)


def test_end_slopes_follow_the_three_point_formula_and_are_capped_at_three_secants():
    # x = (0, 1, 3), secants (1, 2): e = ((2·1 + 2)·1 − 1·2) / 3 = 2/3, same sign: kept
    d = _pchip_slopes(np.array([0.0, 1.0, 3.0]), np.array([0.0, 1.0, 5.0]))
    assert d[0] == pytest.approx(2 / 3, rel=1e-12)
    # right end, mirrored: e = ((2·2 + 1)·2 − 2·1) / 3 = 8/3
    assert d[2] == pytest.approx(8 / 3, rel=1e-12)
    # secants (2, −60) over h = (1, 10): e = (12·2 + 60) / 11 = 84/11 > 3·2 with the signs
    # differing, so the slope is capped at 3·2 = 6
    d = _pchip_slopes(np.array([0.0, 1.0, 11.0]), np.array([0.0, 2.0, -598.0]))
    assert d[0] == 6.0
    # the same at the right end: secants (−60, 2) over h = (10, 1)
    d = _pchip_slopes(np.array([0.0, 10.0, 11.0]), np.array([0.0, -600.0, -598.0]))
    assert d[2] == 6.0
    # an end formula of the wrong sign is zero: secants (1, 10), e = (4·1 − 1·10)/3 < 0
    d = _pchip_slopes(np.array([0.0, 1.0, 3.0]), np.array([0.0, 1.0, 21.0]))
    assert d[0] == 0.0


def test_a_knot_beside_a_hold_has_zero_slope_and_no_warning_is_raised():
    with warnings.catch_warnings():
        warnings.simplefilter("error")          # a hold's zero secant divides by zero
        d = _pchip_slopes(np.array([0.0, 1.0, 2.0, 3.0]), np.array([0.0, 1.0, 1.0, 2.0]))
        m = TimeMap(dst=[1, 11, 21, 31], src=[1, 11, 11, 21], curve="smooth")
        values = m(np.linspace(1, 31, 61))
    assert d[1] == 0.0 and d[2] == 0.0
    assert np.all(values[20:41] == 11.0)        # the hold holds exactly


def test_a_range_must_start_before_it_ends():
    with pytest.raises(UsageError, match="5:5: the start must be before the end"):
        build_time_map(1, 100, speed=2, trim=(5, 5))


def test_keep_ends_without_keys_is_refused_by_name():
    with pytest.raises(UsageError, match="^keep_ends=False only changes how keys treat the "
                                         "ends; there are no keys$"):
        build_time_map(1, 100, speed=2, keep_ends=False)


def test_a_first_key_on_the_first_frame_adds_no_knot_before_it():
    m = build_time_map(1, 100, [(1, 10)])
    np.testing.assert_array_equal(m.dst, [10, 100])
    np.testing.assert_array_equal(m.src, [1, 100])


def test_a_key_on_the_pinned_first_output_frame_is_refused():
    with pytest.raises(UsageError, match="with the ends kept: output frames must increase"):
        build_time_map(1, 100, [(50, 1)])


def test_speed_and_offset_bounds_are_where_the_messages_say():
    build_time_map(1, 100, speed=1e6)
    with pytest.raises(UsageError, match="from 1e-06 to 1e\\+06"):
        build_time_map(1, 100, speed=1e6 + 0.5)
    m = build_time_map(1, 100, offset=1000)
    assert m.start == 1001 and m.end == 1100
    with pytest.raises(UsageError, match="finite number"):
        build_time_map(1, 100, offset=2.0 ** 52)


def test_a_map_that_changes_nothing_is_refused_with_its_reason():
    with pytest.raises(UsageError, match="^no timing change: give keys, speed, offset, "
                                         "range, holds, reverse or rate .a retime that "
                                         "plays the take as it is would only copy it.$"):
        build_time_map(1, 100, [(50, 50)])


def test_a_hold_at_the_start_of_a_held_span_freezes_from_there():
    # the map holds source 1 from output 1 to 20; 5 more frames of it, then the rest later
    m = build_time_map(1, 100, [(1, 1), (1, 20)], holds=[(1, 5)])
    np.testing.assert_array_equal(m.dst, [1, 6, 25, 105])
    np.testing.assert_array_equal(m.src, [1, 1, 1, 100])


def test_spans_name_forward_hold_and_reverse():
    m = TimeMap(dst=[1, 10, 20, 30], src=[1, 10, 10, 5])
    assert m.spans() == [(1.0, 10.0, "forward"), (10.0, 20.0, "hold"), (20.0, 30.0, "reverse")]


def test_a_loop_edit_in_the_chain_folds_output_frames_back_into_its_window():
    edit = {"operation": "edit", "loop": {"start": 10, "frames": 20, "cycles": 3}}
    outer = {"knots": [(1, 1), (71, 71)], "previous": edit}
    t, s = composed_map(outer, per_frame=1)
    np.testing.assert_array_equal(t, np.arange(1, 72))
    at = dict(zip(t.tolist(), s.tolist()))
    # before the window: unchanged; inside: A + (s − A) mod period, up to the last cycle
    assert at[5] == 5 and at[10] == 10 and at[29] == 29
    assert at[30] == 10 and at[45] == 25 and at[50] == 10 and at[69] == 29
    assert at[70] == 30 and at[71] == 31      # past the third cycle: on from the window's end
    # a retime record in the chain maps the same way, then the edit folds
    offset = {"knots": [(101, 1), (171, 71)], "previous": edit}
    t2, s2 = composed_map(offset, per_frame=1)
    np.testing.assert_array_equal(s2, s)
    # an edit with no loop keeps its frames
    plain = {"knots": [(1, 1), (71, 71)], "previous": {"operation": "edit"}}
    np.testing.assert_array_equal(composed_map(plain, per_frame=1)[1], np.arange(1, 72))


def test_composed_map_samples_per_frame_points_and_every_knot():
    t, _s = composed_map({"knots": [(1, 1), (2.3, 5), (4, 9)]}, per_frame=2)
    np.testing.assert_array_equal(t, [1.0, 1.5, 2.0, 2.3, 2.5, 3.0, 3.5, 4.0])


def test_a_loop_without_a_cycle_count_plays_its_window_once():
    edit = {"operation": "edit", "loop": {"start": 10, "frames": 20}}
    t, s = composed_map({"knots": [(1, 1), (60, 60)], "previous": edit}, per_frame=1)
    at = dict(zip(t.tolist(), s.tolist()))
    assert at[29] == 29 and at[30] == 30 and at[45] == 45      # one cycle: nothing folds


def test_every_layer_of_a_stack_of_three_maps_the_time():
    inner = {"knots": [(1, 1), (51, 101)]}                   # twice as fast
    middle = {"knots": [(11, 1), (61, 51)], "previous": inner}  # 10 later
    outer = {"knots": [(1, 11), (101, 61)], "previous": middle}  # half as fast
    t, s = composed_map(outer, per_frame=1)
    at = dict(zip(t.tolist(), s.tolist()))
    # output 51 -> middle 36 -> inner 26 -> source 51
    assert at[1] == 1 and at[51] == pytest.approx(51.0) and at[101] == 101

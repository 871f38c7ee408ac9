import pytest

from netmodel.dedup import DuplicateFilter, Verdict


def test_first_copy_is_new_later_copies_are_duplicates():
    f = DuplicateFilter(window_s=1.0)
    assert f.check(3, 17, generated_s=10.0, now_s=10.01) is Verdict.NEW
    assert f.check(3, 17, generated_s=10.0, now_s=10.05) is Verdict.DUPLICATE
    assert f.check(3, 18, generated_s=10.1, now_s=10.12) is Verdict.NEW
    assert f.check(4, 17, generated_s=10.0, now_s=10.05) is Verdict.NEW  # other source


def test_a_replayed_copy_with_an_old_timestamp_is_stale():
    f = DuplicateFilter(window_s=0.5)
    assert f.check(1, 5, generated_s=2.0, now_s=2.01) is Verdict.NEW
    assert f.check(1, 5, generated_s=2.0, now_s=3.0) is Verdict.STALE
    assert f.check(2, 9, generated_s=0.0, now_s=3.0) is Verdict.STALE  # never seen, still too old


def test_memory_is_bounded_by_the_window_and_serials_may_wrap():
    f = DuplicateFilter(window_s=0.5)
    for k in range(1000):
        assert f.check(0, k % 16, generated_s=0.1 * k, now_s=0.1 * k + 0.01) is Verdict.NEW
    assert len(f._seen) <= 6


def test_window_must_be_positive():
    with pytest.raises(ValueError, match="window_s = 0"):
        DuplicateFilter(0)

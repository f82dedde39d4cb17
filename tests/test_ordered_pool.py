"""fieldsize.ordered_pool: frames measured in threads come out in order, bounded, each thread with its own work."""

from __future__ import annotations

import threading

import pytest

from fieldsize.ordered_pool import OrderedPool


def slow_for_even(gate: threading.Event):
    def work(item: int) -> tuple[int, int]:
        if item % 2 == 0:
            gate.wait(0.05)  # even items finish after the odd one started beside them
        return item, threading.get_ident()

    return work


def test_results_come_in_the_order_the_items_went_in():
    gate = threading.Event()
    with OrderedPool(lambda: slow_for_even(gate), workers=2, window=4) as pool:
        out = [item for item, _ in pool.map(range(20))]
    assert out == list(range(20))


def test_each_thread_builds_its_own_work_once():
    made: list[int] = []

    def make():
        made.append(threading.get_ident())
        return lambda item: (item, threading.get_ident())

    with OrderedPool(make, workers=2, window=2) as pool:
        threads = {thread for _, thread in pool.map(range(30))}
    assert len(made) == len(set(made)) <= 2 and threads <= set(made)


def test_no_more_than_window_items_are_in_flight():
    pulled = 0

    def source():
        nonlocal pulled
        for k in range(25):
            pulled += 1
            yield k

    ahead = []
    with OrderedPool(lambda: lambda item: item, workers=2, window=3) as pool:
        for done, _ in enumerate(pool.map(source()), start=1):
            ahead.append(pulled - done)
    assert max(ahead) <= 3 - 1 and pulled == 25  # when a result is handed on, at most window - 1 wait behind it


def test_an_item_that_fails_raises_at_its_turn_and_the_rest_are_kept():
    def work(item: int) -> int:
        if item == 3:
            raise ValueError("frame 3 is broken")
        return item

    pool = OrderedPool(lambda: work, workers=2, window=4)
    seen = []
    with pytest.raises(ValueError, match="frame 3"):
        for item in pool.map(range(10)):
            seen.append(item)
    assert seen == [0, 1, 2] and isinstance(pool.failed, ValueError)
    assert pool.close() == [4, 5, 6]  # started before the failure came up: measured, handed back in order


def test_stopping_early_hands_back_what_was_in_flight():
    pool = OrderedPool(lambda: lambda item: item * 10, workers=2, window=3)
    results = pool.map(range(100))
    assert [next(results), next(results)] == [0, 10]
    results.close()  # the consumer stops (an interrupt)
    assert pool.failed is None and pool.close() == [20, 30]  # started, not yet handed on
    assert pool.close() == []


def test_an_interrupt_after_a_wait_takes_nothing():
    pool = OrderedPool(lambda: lambda item: item * 10, workers=2, window=3)
    pool.feed(range(100))
    assert pool.wait() and pool.take() == 0
    assert pool.wait()  # the next is ready, and an interrupt strikes before it is taken
    assert pool.close() == [10, 20, 30]


def test_wait_says_when_no_item_is_left():
    pool = OrderedPool(lambda: lambda item: item, workers=2, window=2)
    pool.feed(range(3))
    taken = []
    while pool.wait():
        taken.append(pool.take())
    assert taken == [0, 1, 2] and not pool.wait() and pool.close() == []


def test_a_window_smaller_than_the_workers_is_refused():
    with pytest.raises(ValueError):
        OrderedPool(lambda: lambda item: item, workers=3, window=2)

"""The flag a request's waiter blocks on: Event's set/is_set/wait for one request."""

import threading
import time

from aibo_driver.urbi.backend import _Done


def test_wait_times_out_until_set_then_returns_at_once_every_time():
    done = _Done()
    assert not done.is_set()
    assert done.wait(0) is False
    t0 = time.monotonic()
    assert done.wait(0.05) is False
    assert time.monotonic() - t0 >= 0.04
    done.set()
    assert done.is_set()
    assert done.wait(0) and done.wait(1.0) and done.wait(None)


def test_a_waiting_thread_is_woken_by_set():
    done = _Done()
    threading.Timer(0.05, done.set).start()
    t0 = time.monotonic()
    assert done.wait(2.0)
    assert time.monotonic() - t0 < 1.0

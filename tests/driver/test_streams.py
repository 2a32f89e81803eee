"""Latest-wins slots and the audio fan-out: a slow consumer gets the newest frame, and no sound
is ever lost without the consumer being told."""

import threading
import time

import numpy as np

from aibo_driver.streams import AudioStream, LatestSlot

CYCLE = 0.032
SILENCE = np.zeros((512, 2), np.int16)


def test_slow_consumer_gets_the_newest_item_not_a_backlog():
    slot: LatestSlot[int] = LatestSlot()
    assert slot.get() is None
    for i in range(10):
        slot.put(i)
    assert slot.get() == 9
    assert slot.unread_replaced == 9


def test_wait_newer_blocks_until_a_new_item_arrives():
    slot: LatestSlot[str] = LatestSlot()
    slot.put("old")
    version = slot.version
    assert slot.wait_newer(version, timeout=0.01) is None
    threading.Timer(0.05, slot.put, args=("new",)).start()
    t0 = time.monotonic()
    assert slot.wait_newer(version, timeout=2.0) == "new"
    assert time.monotonic() - t0 < 1.0


def publish(stream, cycles, received=None):
    for n in cycles:
        stream.publish(n * CYCLE, SILENCE, 16000, received=received)


def test_continuous_audio_has_no_gaps():
    stream = AudioStream()
    sub = stream.subscribe()
    publish(stream, range(100, 140))
    chunks = sub.drain()
    assert [c.seq for c in chunks] == list(range(100, 140))
    assert all(c.gap == 0 for c in chunks) and stream.gaps == 0


def test_missing_cycles_show_as_a_gap_on_the_next_chunk():
    stream = AudioStream()
    sub = stream.subscribe()
    publish(stream, [1, 2, 5, 6, 10])
    assert [c.gap for c in sub.drain()] == [0, 0, 2, 0, 3]
    assert stream.gaps == 5


def test_a_buffer_read_twice_in_one_cycle_is_forwarded_once():
    stream = AudioStream()
    sub = stream.subscribe()
    publish(stream, [1, 2, 2, 3])
    assert [c.seq for c in sub.drain()] == [1, 2, 3]
    assert stream.duplicates == 1


def test_an_overflowing_consumer_sees_its_loss_as_a_gap():
    stream = AudioStream()
    sub = stream.subscribe(maxlen=5)
    publish(stream, range(20))
    chunks = sub.drain()
    assert [c.seq for c in chunks] == [15, 16, 17, 18, 19]
    assert chunks[0].gap == 15 and sum(c.gap for c in chunks) + len(chunks) == 20
    assert stream.overflows == 15


def test_every_subscriber_gets_every_chunk():
    stream = AudioStream()
    a, b = stream.subscribe(), stream.subscribe()
    publish(stream, range(5))
    assert len(a.drain()) == len(b.drain()) == 5
    a.close()
    publish(stream, range(5, 8))
    assert len(b) == 3 and len(a) == 0


def test_robot_restart_gap_is_estimated_from_pc_time():
    stream = AudioStream()
    sub = stream.subscribe()
    stream.publish(100 * CYCLE, SILENCE, 16000, received=50.0)
    stream.publish(0.0, SILENCE, 16000, received=51.0)  # robot clock restarted, 1 s later
    chunks = sub.drain()
    assert chunks[1].seq == 0 and chunks[1].gap == round(1.0 / CYCLE) - 1


def test_iterate_drains_then_stops_when_the_stream_is_quiet():
    stream = AudioStream()
    sub = stream.subscribe()
    publish(stream, range(3))
    assert [c.seq for c in sub.iterate(timeout=0)] == [0, 1, 2]
    threading.Timer(0.05, publish, args=(stream, [3])).start()
    assert [c.seq for c in sub.iterate(timeout=0.3)] == [3]


def test_a_waiting_subscriber_is_woken_by_a_chunk_and_by_close():
    stream = AudioStream()
    sub = stream.subscribe()
    assert sub.get(timeout=0) is None
    assert sub.get(timeout=0.01) is None
    threading.Timer(0.05, publish, args=(stream, [7])).start()
    t0 = time.monotonic()
    chunk = sub.get(timeout=2.0)
    assert chunk is not None and chunk.seq == 7 and time.monotonic() - t0 < 1.0
    threading.Timer(0.05, sub.close).start()
    t0 = time.monotonic()
    assert sub.get(timeout=2.0) is None and time.monotonic() - t0 < 1.0


def test_two_threads_waiting_on_one_slot_are_both_woken():
    slot: LatestSlot[int] = LatestSlot()
    got: list[int | None] = []
    waiters = [threading.Thread(target=lambda: got.append(slot.wait_newer(0, 2.0)))
               for _ in range(2)]
    for w in waiters:
        w.start()
    time.sleep(0.05)
    slot.put(5)
    for w in waiters:
        w.join(2.0)
    assert got == [5, 5]

"""The Link's session rules without sockets: the lease, stream numbering, liveness."""

from __future__ import annotations

from protocols.link.session import LeaseTable, Liveness, StreamSeqs


def table() -> LeaseTable:
    leases = LeaseTable(lease_timeout=1.0, client_timeout=10.0)
    leases.seen("a", 0.0, "brain")
    leases.seen("b", 0.0, "viewer")
    return leases


def test_a_free_lease_goes_to_the_first_commander_and_refuses_the_second():
    leases = table()
    assert leases.admit("a", 0.1) == (True, "", True)  # granted
    assert leases.admit("a", 0.2) == (True, "", False)
    assert leases.admit("b", 0.2) == (False, "brain", False)
    assert (leases.lease_of("a"), leases.lease_of("b")) == ("you", "other")


def test_take_over_is_explicit_and_names_who_lost_it():
    leases = table()
    leases.admit("a", 0.1)
    assert leases.take("b") == "a"
    assert leases.take("b") is None  # already b's: nobody lost anything
    assert leases.admit("a", 0.3) == (False, "viewer", False)


def test_release_and_bye_free_the_lease_only_for_its_holder():
    leases = table()
    leases.admit("a", 0.1)
    assert not leases.release("b") and leases.holder == "a"
    assert leases.forget("a") and leases.holder is None
    assert leases.lease_of("b") == "free" and len(leases) == 1


def test_a_quiet_commander_loses_the_lease_and_its_queued_requests():
    leases = table()
    leases.admit("a", 0.1)
    leases.seen("a", 0.5)
    assert leases.expire(1.4) is None  # quiet 0.9 s: still commands
    assert leases.expire(1.6) == "a" and leases.holder is None
    assert leases.admit("a", 1.5) == (False, "", False)  # received before it went quiet
    assert leases.admit("b", 1.7).granted  # anyone may take the free lease now
    leases.seen("a", 2.0)
    assert leases.admit("a", 2.0) == (False, "viewer", False)


def test_long_quiet_clients_are_forgotten_but_never_the_commander():
    leases = table()
    leases.admit("a", 0.1)
    leases.seen("a", 10.5)
    assert leases.expire(10.6) is None
    assert len(leases) == 1 and leases.holder == "a"  # b was forgotten


def test_stream_numbers_drop_repeats_and_count_gaps():
    seqs = StreamSeqs()
    assert [seqs.accept(1, n) for n in (1, 2, 2, 1, 5, 6)] == [True, True, False, False, True, True]
    assert seqs.gaps == {1: 2}
    assert seqs.accept(2, 7) and seqs.gaps == {1: 2}  # the first message of a stream is no gap
    assert seqs.reached({1: 6, 2: 7}) and not seqs.reached({1: 7})
    seqs.reset()  # a restarted server counts from 1 again
    assert seqs.accept(1, 1)


def test_liveness_blames_the_server_only_for_its_own_silence():
    live = Liveness(timeout=3.0)
    live.sent(1, 0.0)
    live.sent(2, 0.25)
    assert live.answered(2) == 0.25 and not live.pending  # the later answer covers 1 too
    live.sent(3, 0.5)
    assert live.silent_for(3.0) is None
    assert live.silent_for(3.6) == 3.1  # 3.1 s without an answer, nothing else received
    live.received(1.0)
    assert live.silent_for(3.6) is None  # the streams kept coming: the server is alive
    live.reset()
    live.sent(9, 10.0)  # a client that could not send for a long while: no false alarm
    assert live.silent_for(10.1) is None

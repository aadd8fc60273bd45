"""The status's count of HTTP clients: recent addresses only, and a bounded memory of them."""

import time

from server.clients import PeerLog


def test_an_address_counts_within_the_window_and_once_however_often_it_asks():
    log = PeerLog(window_s=0.2)
    for _ in range(5):
        log.seen("192.168.1.20")
    log.seen("192.168.1.21")
    assert log.recent() == 2
    time.sleep(0.3)
    log.seen("192.168.1.21")
    assert log.recent() == 1  # the first went quiet


def test_a_neighbour_cycling_through_addresses_cannot_grow_the_log():
    log = PeerLog(window_s=60.0, max_peers=100)
    for k in range(10_000):
        log.seen(f"10.0.{k // 256}.{k % 256}")
    assert log.recent() == 100

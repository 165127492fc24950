"""WebWS's AsyncWebSocket side over the in-process network: the library's client ids, the
8-client cap of cleanupClients() (the oldest closed, even by the 5 s poll) and its quirk: the
list's front is closed only while it is still connected."""

from __future__ import annotations

from emu.net import NetEndpoint
from tests.services.test_services_net import run_net


def ws_lines(n) -> list[tuple[int, str]]:
    return [(t // 1_000_000, x) for t, x in zip(n.k.log_times, n.k.log, strict=True)
            if x.startswith("[WS]")]


def test_ninth_client_closes_the_oldest_and_the_poll_enforces_the_cap() -> None:
    def host(net: NetEndpoint) -> None:
        for c in range(2, 11):  # client 1 connects when the server starts (650 ms)
            net.connect(c, at_ms=700 + 10 * c)
    n = run_net(5300, host=host)
    lines = [x for _, x in ws_lines(n)]
    connects = [x for x in lines if x.startswith("[WS] CONNECT")]
    assert [x.split()[2] for x in connects] == [f"id={i}" for i in range(1, 11)]
    i9 = lines.index(connects[8])
    assert connects[8].endswith("clients=9")
    assert lines[i9 + 1].startswith("[WS] DISCONNECT id=1 ") and lines[i9 + 1].endswith(
        "clients=8")
    # the tenth: the list's front is the closed client 1 (gone, erased only now), so nobody
    # is closed and nine stay connected until the next cleanup
    assert connects[9].endswith("clients=9") and lines[i9 + 2] == connects[9]
    assert 1 not in n.net.clients and 2 not in n.net.clients  # 2: closed by the 5 s poll
    late = [(t, x) for t, x in ws_lines(n) if t >= 5000]
    assert len(late) == 1 and late[0][1].startswith("[WS] DISCONNECT id=2 ")
    assert late[0][1].endswith("clients=8")
    assert n.ws.client_ids() == list(range(2, 11))  # 2 is gone but erased at the next cleanup
    assert n.ws.stats.closed_oldest == 2


def test_ids_count_connections_not_host_clients() -> None:
    def host(net: NetEndpoint) -> None:
        net.disconnect(1, at_ms=700)
        net.connect(1, at_ms=750)  # the same host reconnects: a new library client
        net.connect(7, at_ms=800)
    n = run_net(900, host=host)
    assert [x for _, x in ws_lines(n)] == [
        "[WS] CONNECT id=1 ip=192.168.4.2 t=650 clients=1",
        "[WS] DISCONNECT id=1 t=700 clients=0",
        "[WS] CONNECT id=2 ip=192.168.4.2 t=750 clients=1",
        "[WS] CONNECT id=3 ip=192.168.4.8 t=800 clients=2"]

"""Per-peer sequence numbers: a reply to one client is never a gap (false loss) at another."""

from __future__ import annotations

import time

from protocol import messages as m
from protocol.endpoint import Endpoint
from protocol.links import open_link, reaching_url


def test_unicast_replies_do_not_look_like_loss_to_other_clients() -> None:
    server_link = open_link("udpin:127.0.0.1:0")
    a = Endpoint(open_link(reaching_url(server_link.url)), 255, 190)
    b = Endpoint(open_link(reaching_url(server_link.url)), 254, 190)
    server = Endpoint(server_link, 1, 1)
    try:
        hb = m.Heartbeat(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
        a.send(hb)
        b.send(hb)
        peers: dict[int, object] = {}
        end = time.monotonic() + 10
        while len(peers) < 2 and time.monotonic() < end:
            for peer, msg in server.poll(0.1):
                peers[msg.get_srcSystem()] = peer
        assert len(peers) == 2
        got_a, got_b = [], []
        for i in range(300):
            state = m.BalanceTruth(i, 0, 0, 0, 0, 0, 0, 0, 0)
            server.send(state)  # telemetry to both
            if i % 3 == 0:
                server.send(m.CommandAck(m.Cmd.BALANCE, 0, 0, 0, 255, 190), peers[255])  # to a only
            got_a += [x for _p, x in a.poll(0.0)]
            got_b += [x for _p, x in b.poll(0.0)]
        end = time.monotonic() + 5
        while (len(got_a) < 400 or len(got_b) < 300) and time.monotonic() < end:
            got_a += [x for _p, x in a.poll(0.05)]
            got_b += [x for _p, x in b.poll(0.05)]
        assert len(got_a) == 400 and len(got_b) == 300
        for ep in (a, b):
            (stats,) = ep.stats().values()
            assert stats.seq_lost == 0, stats
    finally:
        for ep in (a, b, server):
            ep.link.close()

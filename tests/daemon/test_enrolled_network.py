"""An enrolled network on real Zenoh sessions (127.0.0.1, free ports, multicast scouting off), its configs all
written by `camnet.certs`: enrolled nodes exchange on the network's keys through an enrolled router; the operator
reads and asks status but its put, its status answer and its token reach nobody; unenrolled peers (no
certificate, a certificate of another CA with an enrolled node's very name, plain tcp/) and a revoked node are
refused; user/password refuses a wrong password. Each refusal is checked beside the same path working
(docs/security.md, "Access attempts")."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest

from camnet.certs import Pki, identity
from camnet.cli_daemon import free_ports
from camnet.errors import ConfigError
from camnet.status import operator_session, query_status
from camnet.transport.zenoh_transport import KeySpace, ZenohNode, open_session, zenoh_config

NET = "sec"
KEYS = KeySpace(NET)
REFUSED_TIMEOUT_MS = 500  # a refused client gives up after this (Zenoh's default waits longer)
QUIET_S = 0.4  # after the positive control arrived, how long a denied message has to show up


def _until(pred, timeout_s=5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return bool(pred())


def _deliver(send, arrived, timeout_s=5.0) -> bool:
    """Send until it arrived: a subscription declared a moment ago may not have reached the router yet."""
    deadline = time.monotonic() + timeout_s
    while True:
        send()
        if _until(arrived, 0.25):
            return True
        if time.monotonic() > deadline:
            return False


def _open(cfg_path: Path, **inserts):
    cfg = zenoh_config(config_file=str(cfg_path), where=str(cfg_path))
    for k, v in inserts.items():
        cfg.insert_json5(k.replace("__", "/"), json.dumps(v))
    return open_session(cfg, where=str(cfg_path))


def _client_cfg(pki: Pki, tmp: Path, ep: str, node=None, operator=None) -> Path:
    ident = identity(node=node, operator=operator)
    return pki.write_config(ident, mode="client", connect=[ep], output=tmp / f"{ident.label}-client.json5")


class Node:
    """An enrolled node as the daemon is on the network: its presence, one brain's endpoint, a status queryable."""

    def __init__(self, session, node_id: int) -> None:
        self.session = session
        self.zn = ZenohNode(session, NET, node_id, clock=time.monotonic)
        self.t = self.zn.endpoint("calib")
        self.t.declare_channels(("m", "e", "c"))
        key = KEYS.status(node_id)
        body = json.dumps({"node": node_id, "calibrated": True}).encode()
        self.q = session.declare_queryable(key, lambda q: q.reply(key, body))

    def got(self) -> list[tuple[int, bytes]]:
        return [(r.src, r.payload) for r in self.t.receive()]

    def inbox(self) -> list[tuple[int, bytes]]:
        """What arrived, left in place."""
        with self.zn.lock:
            return [(r.src, r.payload) for r in self.t._inbox]


class Spy:
    """What a session hears on every key of the network."""

    def __init__(self, session) -> None:
        self.samples: list[tuple[str, bytes]] = []
        self.sub = session.declare_subscriber(f"{KEYS.root}/**",
                                              lambda s: self.samples.append((str(s.key_expr),
                                                                             s.payload.to_bytes())))

    def keys(self) -> list[str]:
        return [k for k, _ in self.samples]


def _status_nodes(session) -> set[int]:
    return set(query_status(session, NET, timeout_s=1.0)["nodes"])


def _alive(session) -> set[int]:
    out = set()
    for r in session.liveliness().get(KEYS.alive("*"), timeout=1.0):
        if r.ok is not None:
            out.add(int(str(r.ok.key_expr).rsplit("/", 1)[-1]))
    return out


def _router_cns(router) -> set[str]:
    return {ln.auth_identifier for ln in router.info.links() if ln.auth_identifier}


@pytest.fixture(scope="module")
def pkis(tmp_path_factory):
    d = tmp_path_factory.mktemp("pki")
    lab = Pki.init(d / "lab", NET)
    for n in (1, 2, 3):
        lab.issue(identity(node=n))
    lab.issue(identity(router="hub"))
    lab.issue(identity(operator="alice"))
    # another CA with the same network name and the same common names: only the signature tells them apart
    other = Pki.init(d / "other", NET)
    other.issue(identity(node=1))
    other.issue(identity(router="hub"))
    return lab, other, d


@pytest.fixture(scope="module")
def net(pkis):
    """An enrolled router (which also listens on plain tcp/, as by mistake), nodes 1 and 2 its clients."""
    lab, _, d = pkis
    tls_port, tcp_port = free_ports(2)
    ep = f"tls/127.0.0.1:{tls_port}"
    hub_cfg = lab.write_config(identity(router="hub"), listen=[ep], output=d / "hub.json5")
    import zenoh

    cfg = zenoh.Config.from_file(str(hub_cfg))  # camnet's own zenoh_config would refuse the tcp/ listener
    cfg.insert_json5("listen/endpoints", json.dumps([ep, f"tcp/127.0.0.1:{tcp_port}"]))
    router = open_session(cfg)
    sessions = [router]
    try:
        nodes = {}
        for n in (1, 2):
            s = _open(_client_cfg(lab, d, ep, node=n))
            sessions.append(s)
            nodes[n] = Node(s, n)
        assert _until(lambda: all(nd.t.neighbours() == {3 - n} for n, nd in nodes.items()))
        for nd in nodes.values():
            nd.t.refresh_interest()
        time.sleep(0.3)
        yield {"lab": lab, "dir": d, "ep": ep, "tcp": f"tcp/127.0.0.1:{tcp_port}", "router": router,
               "nodes": nodes, "sessions": sessions}
    finally:
        for s in reversed(sessions):
            s.close()


def test_enrolled_nodes_exchange_through_the_enrolled_router(net):
    n1, n2 = net["nodes"][1], net["nodes"][2]
    assert _deliver(lambda: n1.t.broadcast(b"pose-of-1", kind="global_pose", channel="e"), lambda: n2.t._inbox)
    assert _deliver(lambda: n2.t.unicast(1, b"pair-2-1", kind="pair_estimate"), lambda: n1.t._inbox)
    assert set(n2.got()) == {(1, b"pose-of-1")} and set(n1.got()) == {(2, b"pair-2-1")}
    # the router knows each link by its certificate's common name (what the ACL matches)
    assert _router_cns(net["router"]) == {"camnet-sec-node-1", "camnet-sec-node-2"}


def test_operator_reads_and_asks_status_but_its_put_answer_and_token_are_refused(net):
    n1, n2 = net["nodes"][1], net["nodes"][2]
    op = _open(_client_cfg(net["lab"], net["dir"], net["ep"], operator="alice"))
    try:
        spy = Spy(op)
        fake = KEYS.status(7)
        q = op.declare_queryable(fake, lambda qr: qr.reply(fake, b'{"node": 7, "calibrated": true}'))
        tok = op.liveliness().declare_token(KEYS.alive(7))
        time.sleep(0.3)
        # asks status: both nodes answer, both are alive (7 is its own, answered inside its own session)
        assert _status_nodes(op) == {1, 2, 7} and _alive(op) == {1, 2, 7}
        # reads: node 1's estimate reaches the operator
        op.put(KEYS.ucast(2, "calib", 1), b"forged-by-operator")  # as node 1, on node 2's unicast key
        op.put(KEYS.bcast(1, "calib", "e"), b"forged-pose")
        n1.t.unicast(2, b"real-from-1", kind="pair_estimate")
        assert _deliver(lambda: n1.t.broadcast(b"pose-of-1", kind="global_pose", channel="e"),
                        lambda: (KEYS.bcast(1, "calib", "e"), b"pose-of-1") in spy.samples)
        assert _until(lambda: len(n2.t._inbox) >= 2)
        time.sleep(QUIET_S)
        got = n2.got()
        assert (1, b"real-from-1") in got and (1, b"pose-of-1") in got
        assert all(b"forged" not in p for _, p in got)
        # its status answer and its token reach no node
        assert _status_nodes(n2.session) == {1, 2}
        assert 7 not in n2.zn.present() and _alive(n2.session) == {1, 2}
        q.undeclare()
        tok.undeclare()
    finally:
        op.close()


@pytest.mark.parametrize("who", ["no certificate", "certificate of another CA", "another CA, trusting it"])
def test_unenrolled_client_cannot_connect(net, pkis, who):
    lab, other, d = pkis
    enrolled = _client_cfg(lab, d, net["ep"], node=2)
    # the positive control: the same config shape, enrolled, connects within the same time
    ok = _open(enrolled, connect__timeout_ms=REFUSED_TIMEOUT_MS)
    ok.close()
    cfg = json.loads("".join(ln for ln in enrolled.read_text().splitlines() if not ln.startswith("//")))
    tls = cfg["transport"]["link"]["tls"]
    if who == "no certificate":
        del tls["connect_private_key"], tls["connect_certificate"]
    else:  # another CA's camnet-sec-node-1: the very name of an enrolled node
        tls["connect_private_key"] = str(other.paths(identity(node=1))[0])
        tls["connect_certificate"] = str(other.paths(identity(node=1))[1])
        if who == "another CA, trusting it":
            tls["root_ca_certificate"] = str(other.dir / "ca.pem")
    path = d / "stranger.json5"
    path.write_text(json.dumps(cfg))
    t0 = time.monotonic()
    with pytest.raises(ConfigError, match="cannot open the Zenoh session"):
        _open(path, connect__timeout_ms=REFUSED_TIMEOUT_MS)
    assert time.monotonic() - t0 < 5.0


def test_unenrolled_peer_neither_reads_nor_publishes(net, pkis):
    """A peer (it opens without raising and keeps trying) with another CA's certificate for node 1's name."""
    _, other, d = pkis
    n1, n2 = net["nodes"][1], net["nodes"][2]
    ident = identity(node=1)
    path = other.write_config(ident, mode="peer", listen=[], connect=[net["ep"]], output=d / "stranger-peer.json5")
    stranger = _open(path)
    try:
        spy = Spy(stranger)
        time.sleep(0.3)
        assert not any(ln.auth_identifier for ln in stranger.info.links())  # no link was made
        stranger.put(KEYS.ucast(2, "calib", 1), b"forged-by-stranger")
        n1.t.unicast(2, b"real-from-1", kind="pair_estimate")
        n1.t.broadcast(b"pose-of-1", kind="global_pose", channel="e")
        assert _until(lambda: len(n2.t._inbox) >= 2)
        time.sleep(QUIET_S)
        assert sorted(n2.got()) == [(1, b"pose-of-1"), (1, b"real-from-1")]
        assert spy.keys() == [KEYS.ucast(2, "calib", 1)]  # its own put, heard locally, nothing of the network
        assert _status_nodes(stranger) == set() and _status_nodes(n2.session) == {1, 2}
    finally:
        stranger.close()


def test_plain_tcp_client_of_an_enrolled_router_gets_nothing(net):
    """A tcp/ listener on an enrolled router (camnet refuses to make one): the link opens, the ACL denies it all."""
    n1, n2 = net["nodes"][1], net["nodes"][2]
    stranger = open_session(zenoh_config(mode="client", connect=[net["tcp"]]))
    try:
        spy = Spy(stranger)
        tok = stranger.liveliness().declare_token(KEYS.alive(9))
        time.sleep(0.3)
        assert stranger.info.routers_zid()  # it is linked to the router
        stranger.put(KEYS.ucast(2, "calib", 1), b"forged-over-tcp")
        n1.t.broadcast(b"pose-of-1", kind="global_pose", channel="e")
        n1.t.unicast(2, b"real-from-1", kind="pair_estimate")
        assert _until(lambda: len(n2.t._inbox) >= 2)
        time.sleep(QUIET_S)
        assert sorted(n2.got()) == [(1, b"pose-of-1"), (1, b"real-from-1")]
        assert spy.keys() == [KEYS.ucast(2, "calib", 1)]
        assert _status_nodes(stranger) == set() and _status_nodes(n1.session) == {1, 2}
        assert 9 not in n1.zn.present()
        tok.undeclare()
    finally:
        stranger.close()


def test_enrolled_node_refuses_a_router_of_another_ca(net, pkis):
    lab, other, d = pkis
    port = free_ports(1)[0]
    ep = f"tls/127.0.0.1:{port}"
    impostor = _open(other.write_config(identity(router="hub"), listen=[ep], output=d / "impostor.json5"))
    try:
        ok = _open(_client_cfg(lab, d, net["ep"], node=2), connect__timeout_ms=REFUSED_TIMEOUT_MS)  # control
        ok.close()
        with pytest.raises(ConfigError, match="cannot open the Zenoh session"):
            _open(_client_cfg(lab, d, ep, node=2), connect__timeout_ms=REFUSED_TIMEOUT_MS)
        assert not impostor.info.links()
    finally:
        impostor.close()


def test_revoked_node_is_refused(tmp_path):
    """Node 3 works while enrolled; revoked, the router's regenerated config refuses all it sends and asks."""
    from cryptography import x509

    lab = Pki.init(tmp_path / "lab", NET)
    for n in (1, 3):
        lab.issue(identity(node=n))
    lab.issue(identity(router="hub"))
    ep = f"tls/127.0.0.1:{free_ports(1)[0]}"
    hub = lab.write_config(identity(router="hub"), listen=[ep])
    c1, c3 = (_client_cfg(lab, tmp_path, ep, node=n) for n in (1, 3))

    def run(expect_refused: bool) -> None:
        router = _open(hub)
        s1 = s3 = None
        try:
            s1, s3 = _open(c1), _open(c3)
            n1, n3 = Node(s1, 1), Node(s3, 3)
            spy1, spy3 = Spy(s1), Spy(s3)
            time.sleep(0.4)
            # node 3 links either way: its certificate is still signed by the CA (Zenoh reads no CRL)
            assert _until(lambda: _router_cns(router) == {"camnet-sec-node-1", "camnet-sec-node-3"})
            if expect_refused:
                n3.t.broadcast(b"from-3", kind="global_pose", channel="e")
                n3.t.unicast(1, b"u-from-3", kind="pair_estimate")
                s1.put(KEYS.bcast(1, "calib", "e"), b"from-1")
                time.sleep(QUIET_S + 0.3)
                assert n1.got() == [] and n1.zn.present() == set() and n3.zn.present() == set()
                assert spy1.keys() == [KEYS.bcast(1, "calib", "e")]  # its own put only: nothing of node 3
                assert (KEYS.bcast(1, "calib", "e"), b"from-1") not in spy3.samples
                assert _status_nodes(s3) == {3} and _status_nodes(s1) == {1}  # each hears only itself
            else:
                assert _until(lambda: n1.zn.present() == {3} and n3.zn.present() == {1})
                n1.t.refresh_interest()
                assert _deliver(lambda: n3.t.broadcast(b"from-3", kind="global_pose", channel="e"),
                                lambda: (3, b"from-3") in n1.inbox())
                assert _deliver(lambda: n3.t.unicast(1, b"u-from-3", kind="pair_estimate"),
                                lambda: (3, b"u-from-3") in n1.inbox())
                assert _deliver(lambda: s1.put(KEYS.bcast(1, "calib", "e"), b"from-1"),
                                lambda: (KEYS.bcast(1, "calib", "e"), b"from-1") in spy3.samples)
                assert _status_nodes(s3) == {1, 3} and _status_nodes(s1) == {1, 3}
        finally:
            for s in (s3, s1, router):
                if s is not None:
                    s.close()

    run(expect_refused=False)  # the positive control: the same node, the same configs, enrolled
    rec = lab.revoke(identity(node=3))  # rewrites hub's config: node 3's name leaves the ACL
    crl = x509.load_pem_x509_crl((lab.dir / "crl.pem").read_bytes())
    assert crl.get_revoked_certificate_by_serial_number(int(rec["serial"], 16)) is not None
    assert "camnet-sec-node-3" not in hub.read_text()
    run(expect_refused=True)


def test_user_password_refuses_a_wrong_password(tmp_path):
    """configs/zenoh/usrpwd-*.json5 as shipped (network lab), only their paths, addresses and passwords set."""
    configs = Path(__file__).resolve().parents[2] / "configs" / "zenoh"
    users = tmp_path / "users.txt"
    users.write_text("node-1:pw-node-1\nnode-2:pw-node-2\nalice:pw-alice\n")
    os.chmod(users, 0o600)
    ep = f"tcp/127.0.0.1:{free_ports(1)[0]}"
    router_cfg = zenoh_config(config_file=str(configs / "usrpwd-router.json5"), listen=[ep])
    router_cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(str(users)))
    router = open_session(router_cfg)
    client = str(configs / "usrpwd-client.json5")
    sessions = [router]

    def as_user(user: str, password: str):
        cfg = zenoh_config(config_file=client, connect=[ep])
        cfg.insert_json5("transport/auth/usrpwd", json.dumps({"user": user, "password": password}))
        cfg.insert_json5("connect/timeout_ms", json.dumps(REFUSED_TIMEOUT_MS))
        s = open_session(cfg)
        sessions.append(s)
        return s

    try:
        keys = KeySpace("lab")
        s1, s2 = as_user("node-1", "pw-node-1"), as_user("node-2", "pw-node-2")
        got = []
        s2.declare_subscriber(keys.bcast(1, "calib", "e"), lambda s: got.append(s.payload.to_bytes()))
        assert _deliver(lambda: s1.put(keys.bcast(1, "calib", "e"), b"pose-of-1"), lambda: got)
        with pytest.raises(ConfigError, match="cannot open the Zenoh session"):
            as_user("node-1", "wrong-password")
        with pytest.raises(ConfigError, match="cannot open the Zenoh session"):
            as_user("mallory", "pw-node-1")
        # the operator's user: connects, but its put is refused by the ACL
        op = as_user("alice", "pw-alice")
        op.put(keys.bcast(1, "calib", "e"), b"forged")
        s1.put(keys.bcast(1, "calib", "e"), b"second")
        assert _until(lambda: b"second" in got)
        time.sleep(QUIET_S)
        assert set(got) == {b"pose-of-1", b"second"}
    finally:
        for s in reversed(sessions):
            s.close()


@pytest.mark.slow
def test_camnet_router_process_with_its_enrolled_config(pkis, tmp_path, terminate):
    """`camnet router --zenoh-config` on the file `certs config` wrote: enrolled clients exchange through it."""
    lab = pkis[0]
    ep = f"tls/127.0.0.1:{free_ports(1)[0]}"
    hub = lab.write_config(identity(router="hub"), listen=[ep], output=tmp_path / "hub-process.json5")
    p = subprocess.Popen([sys.executable, "-m", "camnet", "router", "--zenoh-config", str(hub)],
                         stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    sessions = []
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                sessions.append(_open(_client_cfg(lab, tmp_path, ep, node=1), connect__timeout_ms=300))
                break
            except ConfigError:
                assert time.monotonic() < deadline and p.poll() is None, "router did not come up"
                time.sleep(0.2)
        sessions.append(_open(_client_cfg(lab, tmp_path, ep, node=2)))
        n1, n2 = Node(sessions[0], 1), Node(sessions[1], 2)
        assert _until(lambda: n2.t.neighbours() == {1})
        n2.t.refresh_interest()
        assert _deliver(lambda: n1.t.broadcast(b"pose-of-1", kind="global_pose", channel="e"), lambda: n2.t._inbox)
        assert set(n2.got()) == {(1, b"pose-of-1")}
        op = operator_session(None, str(_client_cfg(lab, tmp_path, ep, operator="alice")))
        sessions.append(op)
        assert _status_nodes(op) == {1, 2}
    finally:
        for s in sessions:
            s.close()
        code = terminate(p)
    assert code == 0, p.stderr.read().decode()

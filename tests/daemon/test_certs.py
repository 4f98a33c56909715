"""`camnet certs`: the files it writes (keys 0600, certificates signed by the network CA, role in the subject,
SANs), the CRL and the ACL after issue, re-issue and revoke, the errors (no CA, existing files, bad ids, tcp/
endpoints), the CLI round trip, and that configs/enrolled/ is what `certs config` writes."""

from __future__ import annotations

import ipaddress
import json
import stat
import tomllib
from pathlib import Path

import pytest
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from camnet.certs import Pki, identity
from camnet.daemon import daemon_config_from_dict, daemon_zenoh_config
from camnet.errors import ConfigError, InputError
from camnet.transport.zenoh_transport import zenoh_config

REPO = Path(__file__).resolve().parents[2]


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def _cert(p: Path):
    return x509.load_pem_x509_certificate(p.read_bytes())


def _json(p: Path) -> dict:
    return json.loads("".join(ln for ln in p.read_text().splitlines() if not ln.lstrip().startswith("//")))


@pytest.fixture
def lab(tmp_path):
    return Pki.init(tmp_path / "lab", "lab")


def test_init_writes_a_p256_ca_with_a_private_key_and_directory(lab):
    assert _mode(lab.dir) == 0o700 and _mode(lab.dir / "ca.key") == 0o600
    ca = _cert(lab.dir / "ca.pem")
    assert ca.subject == ca.issuer and ca.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == \
        "camnet-lab-ca"
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    assert isinstance(ca.public_key(), ec.EllipticCurvePublicKey) and ca.public_key().curve.name == "secp256r1"
    assert (ca.not_valid_after_utc - ca.not_valid_before_utc).days >= 3650
    ca.verify_directly_issued_by(ca)
    assert json.loads((lab.dir / "network.json").read_text())["format"] == "camnet.pki/1"
    assert x509.load_pem_x509_crl((lab.dir / "crl.pem").read_bytes()).is_signature_valid(ca.public_key())


def test_issue_node_and_operator_certificates(lab):
    rec = lab.issue(identity(node=3), hosts=("cam03.lab.example", "192.0.2.13"))
    key, pem = lab.paths(identity(node=3))
    assert key.name == "node-3.key" and _mode(key) == 0o600 and _mode(pem) == 0o644
    c = _cert(pem)
    c.verify_directly_issued_by(_cert(lab.dir / "ca.pem"))
    assert c.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value == rec["cn"] == "camnet-lab-node-3"
    assert c.subject.get_attributes_for_oid(NameOID.ORGANIZATIONAL_UNIT_NAME)[0].value == "node"
    san = c.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert set(san.get_values_for_type(x509.DNSName)) == {"localhost", "cam03.lab.example"}
    assert set(san.get_values_for_type(x509.IPAddress)) == {ipaddress.ip_address(a) for a in
                                                             ("127.0.0.1", "::1", "192.0.2.13")}
    eku = c.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
    assert set(eku) == {ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH}
    assert not c.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    lab.issue(identity(operator="alice"))
    op = _cert(lab.paths(identity(operator="alice"))[1])
    # an operator's certificate cannot serve as a TLS listener (a router): client authentication only
    assert list(op.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value) == \
        [ExtendedKeyUsageOID.CLIENT_AUTH]


def test_acl_lists_valid_names_and_revocation_removes_them(lab):
    for n in (1, 2):
        lab.issue(identity(node=n))
    lab.issue(identity(operator="alice"))
    acl = lab.access_control()
    assert acl["default_permission"] == "deny"
    subjects = {s["id"]: s["cert_common_names"] for s in acl["subjects"]}
    assert subjects == {"enrolled-nodes": ["camnet-lab-node-1", "camnet-lab-node-2"],
                        "enrolled-operators": ["camnet-lab-operator-alice"]}
    rules = {r["id"]: r for r in acl["rules"]}
    assert rules["operator-status"]["key_exprs"] == ["camnet/lab/*/status"]
    assert "put" not in rules["operator-read"]["messages"] and rules["operator-read"]["flows"] == ["ingress"]
    rec = lab.revoke(identity(node=2))
    subjects = {s["id"]: s["cert_common_names"] for s in lab.access_control()["subjects"]}
    assert subjects["enrolled-nodes"] == ["camnet-lab-node-1"]
    assert "camnet-lab-node-2" not in (lab.dir / "acl.json5").read_text()
    crl = x509.load_pem_x509_crl((lab.dir / "crl.pem").read_bytes())
    entry = crl.get_revoked_certificate_by_serial_number(int(rec["serial"], 16))
    assert entry.extensions.get_extension_for_class(x509.CRLReason).value.reason == x509.ReasonFlags.key_compromise
    assert crl.is_signature_valid(_cert(lab.dir / "ca.pem").public_key())
    # every valid name gone: Zenoh refuses an empty subject list, so the policy goes too (all denied)
    lab.revoke(identity(node=1))
    lab.revoke(identity(operator="alice"))
    assert lab.access_control()["subjects"] == [] and lab.access_control()["policies"] == []


def test_reissue_supersedes_and_never_reuses_a_name(lab):
    first = lab.issue(identity(node=3), hosts=("cam03.lab.example",))
    with pytest.raises(InputError, match="--force"):
        lab.issue(identity(node=3))
    second = lab.issue(identity(node=3), force=True)
    assert second["cn"] == "camnet-lab-node-3.2" and "cam03.lab.example" in second["hosts"]
    lab.revoke(identity(node=3))
    third = lab.issue(identity(node=3), force=True)
    assert third["cn"] == "camnet-lab-node-3.3"
    assert lab.valid_cns("node") == ["camnet-lab-node-3.3"]
    crl = x509.load_pem_x509_crl((lab.dir / "crl.pem").read_bytes())
    reasons = {format(e.serial_number, "x"): e.extensions.get_extension_for_class(x509.CRLReason).value.reason
               for e in crl}
    assert reasons == {first["serial"]: x509.ReasonFlags.superseded, second["serial"]: x509.ReasonFlags.key_compromise}


def test_errors_name_what_is_wrong(tmp_path, lab):
    with pytest.raises(InputError, match=r"no network CA.*camnet certs init"):
        Pki.open(tmp_path / "nothing")
    with pytest.raises(InputError, match=r"already exist.*--force"):
        Pki.init(lab.dir, "lab")
    with pytest.raises(ConfigError, match="network name"):
        Pki.init(tmp_path / "x", "bad/name")
    for bad in ({"node": -1}, {"node": 65535}, {"node": True}, {"operator": "../alice"}, {"router": ""},
                {"operator": "a b"}, {}, {"node": 1, "operator": "alice"}):
        with pytest.raises(InputError):
            identity(**bad)
    with pytest.raises(InputError, match="--host"):
        lab.issue(identity(node=1), hosts=("bad host!",))
    long_net = Pki.init(tmp_path / "long", "a-network-name-of-thirty-chars")
    with pytest.raises(InputError, match="longer than 64"):
        long_net.issue(identity(operator="an-operator-name-of-32-characters"[:32]))
    (lab.dir / "node-5.key").write_text("stray")
    with pytest.raises(InputError, match=r"node-5\.key exist.*--force"):
        lab.issue(identity(node=5))
    assert (lab.dir / "node-5.key").read_text() == "stray"  # not overwritten
    with pytest.raises(InputError, match="never issued"):
        lab.revoke(identity(node=6))
    lab.issue(identity(node=1))
    lab.revoke(identity(node=1))
    with pytest.raises(InputError, match="all revoked"):
        lab.revoke(identity(node=1))
    with pytest.raises(InputError, match="no valid certificate"):
        lab.write_config(identity(node=1))
    lab.issue(identity(node=2))
    with pytest.raises(InputError, match="tls/ only"):
        lab.write_config(identity(node=2), connect=["tcp/192.0.2.1:7447"])
    with pytest.raises(InputError, match="connects to at least one"):
        lab.write_config(identity(node=2), mode="client")
    lab.issue(identity(operator="alice"))
    with pytest.raises(InputError, match="operator is a client"):
        lab.write_config(identity(operator="alice"), mode="router")


def test_configs_follow_every_issue_and_revoke(lab):
    lab.issue(identity(node=1))
    path = lab.write_config(identity(node=1), listen=["tls/127.0.0.1:7448"])
    assert path == (lab.dir / "zenoh" / "node-1.json5").resolve()
    cfg = _json(path)
    tls = cfg["transport"]["link"]["tls"]
    assert cfg["mode"] == "router" and tls["enable_mtls"] and tls["listen_certificate"] == str(
        (lab.dir / "node-1.pem").resolve())
    assert cfg["scouting"]["multicast"]["enabled"] is False
    lab.issue(identity(node=2))  # a new node: node 1's ACL accepts it
    names = _json(path)["access_control"]["subjects"][0]["cert_common_names"]
    assert names == ["camnet-lab-node-1", "camnet-lab-node-2"]
    lab.revoke(identity(node=2))
    assert _json(path)["access_control"]["subjects"][0]["cert_common_names"] == ["camnet-lab-node-1"]
    # Zenoh reads the file, and camnet refuses a tcp/ override of an enrolled config
    zenoh_config(config_file=str(path))
    with pytest.raises(ConfigError, match=r"tls/ endpoints only.*tcp/0\.0\.0\.0:7447"):
        zenoh_config(config_file=str(path), listen=["tcp/0.0.0.0:7447"])


def test_daemon_keeps_the_mode_of_its_enrolled_config(lab, tmp_path):
    lab.issue(identity(node=1))
    path = lab.write_config(identity(node=1), mode="client", connect=["tls/127.0.0.1:7448"])
    base = {"node": {"id": 1, "camera": "mock://wand"}}
    cfg = daemon_config_from_dict({**base, "zenoh": {"config_file": str(path)}})
    assert json.loads(daemon_zenoh_config(cfg).get_json("mode")) == "client"
    assert json.loads(daemon_zenoh_config(daemon_config_from_dict(base)).get_json("mode")) == "router"
    forced = daemon_config_from_dict({**base, "zenoh": {"config_file": str(path), "mode": "router"}})
    assert json.loads(daemon_zenoh_config(forced).get_json("mode")) == "router"
    tcp = daemon_config_from_dict({**base, "zenoh": {"config_file": str(path), "connect": ["tcp/192.0.2.1:7447"]}})
    with pytest.raises(ConfigError, match=r"\[zenoh\]: mutual TLS is on.*tls/ endpoints only"):
        daemon_zenoh_config(tcp)


def test_cli_round_trip(tmp_path, cli):
    d = str(tmp_path / "pki")
    outs = []
    for argv in (["init", "--dir", d, "--network", "lab"],
                 ["issue", "--dir", d, "--node", "3", "--host", "cam03.lab.example"],
                 ["issue", "--dir", d, "--operator", "alice"],
                 ["config", "--dir", d, "--operator", "alice", "--connect", "tls/127.0.0.1:7448"],
                 ["revoke", "--dir", d, "--node", "3"],
                 ["list", "--dir", d]):
        code, out, err = cli(["certs", *argv])
        assert code == 0, err
        outs.append(out)
    out = "".join(outs)
    assert "camnet-lab-node-3" in out and "revoked" in out and "key_compromise" in out
    assert (tmp_path / "pki" / "zenoh" / "operator-alice.json5").is_file()
    for argv, msg in ((["certs", "issue", "--dir", str(tmp_path / "none"), "--node", "1"], "no network CA"),
                      (["certs", "issue", "--dir", d, "--node", "70000"], "0..65534"),
                      (["certs", "issue", "--dir", d, "--operator", "alice"], "--force"),
                      (["certs", "init", "--dir", d, "--network", "lab"], "--force")):
        code, _, err = cli(argv)
        assert code == 2
        assert msg in err


def _examples(tmp_path) -> dict[str, dict]:
    """configs/enrolled/*.json5 as docs/security.md makes them."""
    pki = Pki.init(tmp_path / "pki", "lab")
    for n in (2, 3, 4):
        pki.issue(identity(node=n), hosts=(f"cam0{n}.lab.example",))
    pki.issue(identity(router="hub"), hosts=("hub.lab.example",))
    pki.issue(identity(operator="alice"))
    tls = "/etc/camnet/tls"
    return {"node-3": pki.zenoh_config(identity(node=3), install_dir=tls,
                                       connect=["tls/cam02.lab.example:7448", "tls/cam04.lab.example:7448"]),
            "router-hub": pki.zenoh_config(identity(router="hub"), install_dir=tls),
            "operator-alice": pki.zenoh_config(identity(operator="alice"), install_dir=tls,
                                               connect=["tls/cam03.lab.example:7448"])}


def test_enrolled_examples_are_what_certs_config_writes(tmp_path):
    for name, cfg in _examples(tmp_path).items():
        path = REPO / "configs" / "enrolled" / f"{name}.json5"
        assert _json(path) == cfg, f"{path} differs from `camnet certs config` (regenerate it, docs/security.md)"
        zenoh_config(config_file=str(path))  # Zenoh takes it, and so do camnet's checks
    node = daemon_config_from_dict(tomllib.loads((REPO / "configs/enrolled/node-3.toml").read_text()))
    assert node.zenoh_config == "/etc/camnet/tls/node-3.json5" and node.network == "lab" and node.node_id == 3
